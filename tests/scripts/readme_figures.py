#!/usr/bin/env python3
"""Every measured figure the README quotes is in the docs section it cites.

    python3 tests/scripts/readme_figures.py [--list]

A citation is a docs file and a section, as the README writes them: `` `docs/NAME.md`, "Title" ``
(or with the file as a link). The section is the heading whose title is ``Title`` (backticks
aside) down to the next heading of its level or above, or a paragraph that opens with
``**Title**`` (or ``**Title.**``) down to the next such bold opening or heading; a title may go on after
a colon, a comma or in parentheses (``The planner (`planner`, issue 36)``). The figures a
citation vouches for are those of the README's text before it, back to the paragraph's or
the bullet's start or the previous citation in it: every number with a decimal point, a
percentage, a ratio (``1.3 times``, ``2×``) or thousands (``1,600``), both ends of a range
(``85 to 91 %``); code spans, dates and versions aside. Each must
appear in the section, as written or rounded from a longer figure there (0.36 from 0.356).

Exits 1 listing every figure that is not in its section, every citation of a section that does
not exist, and every docs file named without a section right after figures. ``--list`` prints every citation with its figures."""

import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]

CITATION = re.compile(
    r"\[?`(docs/[a-z-]+\.md)`\]?(?:\(docs/[a-z-]+\.md\))?,\s+\"([^\"]+)\"", re.S
)
# A docs file named with no section after it (a link's target is part of the name).
BARE = re.compile(
    r"\[`(docs/[a-z-]+\.md)`\]\(docs/[a-z-]+\.md\)(?!,\s+\")|(?<!\[)`(docs/[a-z-]+\.md)`(?!\]|,\s+\")"
)
RANGE = re.compile(r"(\d+(?:\.\d+)?)(\s*(?:to|–)\s*\d+(?:\.\d+)?(\s?%|\s?×))")
CODE = re.compile(r"`[^`]*`")
DATE = re.compile(r"\b\d{4}-\d{2}-\d{2}\b")
VERSION = re.compile(r"\b\d+\.\d+\.\d+\b")
# A decimal, a percentage, or a ratio ("2.5 times", "4×", but not a size, "400×300"); thousands
# may be comma-separated.
FIGURE = re.compile(
    r"(?<![\w.])(\d{1,3}(?:,\d{3})+|\d+)(\.\d+)?(?:(\s?%)|(\s?×(?!\s?\d)|\s+times\b))?"
)


def figures(text):
    """The measured figures of a README passage, as strings like ``0.36``, ``97.8 %``, ``4×``."""
    text = VERSION.sub(" ", DATE.sub(" ", CODE.sub(" ", text)))
    # The first end of a range has the unit of the second ("85 to 91 %").
    text = RANGE.sub(lambda m: m.group(1) + m.group(3) + m.group(2), text)
    found = []
    for m in FIGURE.finditer(text):
        whole, decimals, percent, times = m.groups()
        if decimals is None and percent is None and times is None and "," not in whole:
            continue
        places = len(decimals) - 1 if decimals else 0
        if "," in whole and not decimals:
            # "about 1,600" is 1,599 rounded: as many places as it has trailing zeros.
            digits = whole.replace(",", "")
            places = -(len(digits) - len(digits.rstrip("0")))
        found.append((float(whole.replace(",", "") + (decimals or "")), places, m.group(0).strip()))
    return found


def numbers(text):
    """Every number in a docs section, with its decimals."""
    out = []
    for m in re.finditer(r"(?<![\w.])(\d{1,3}(?:,\d{3})+|\d+)(\.\d+)?", text):
        out.append(float(m.group(1).replace(",", "") + (m.group(2) or "")))
    return out


def plain(title):
    return re.sub(r"[`*]", "", title).strip().rstrip(".").strip().lower()


def titled(text, want):
    """Whether a heading's or bold opening's ``text`` is the title ``want``: the same, or it
    followed by a colon or a parenthesis (``The planner (`planner`, issue 36)``)."""
    text = plain(text)
    return text == want or any(text.startswith(want + tail) for tail in (":", " (", ",", " —", "."))


def prose(doc):
    """``doc``'s lines, with those of code blocks blanked (a shell comment is no heading)."""
    lines, fenced = [], False
    for line in doc.splitlines():
        if line.startswith("```"):
            fenced = not fenced
            lines.append("")
            continue
        lines.append("" if fenced else line)
    return lines


def section(doc, title):
    """The text of the section of ``doc`` titled ``title``, or None."""
    lines = prose(doc)
    want = plain(title)
    for i, line in enumerate(lines):
        heading = re.match(r"(#+)\s+(.*)", line)
        if heading and titled(heading.group(2), want):
            level = len(heading.group(1))
            end = next((j for j in range(i + 1, len(lines))
                        if (h := re.match(r"(#+)\s", lines[j])) and len(h.group(1)) <= level), len(lines))
            return "\n".join(lines[i:end])
        bold = re.match(r"\*\*(.+?)\*\*", line)
        if bold and titled(bold.group(1), want):
            end = next((j for j in range(i + 1, len(lines))
                        if re.match(r"\*\*[^*]+\*\*", lines[j]) or re.match(r"#+\s", lines[j])), len(lines))
            return "\n".join(lines[i:end])
    return None


def present(figure, places, candidates):
    """Whether ``figure`` (given to ``places`` decimals) is one of ``candidates``, or rounds from one."""
    return any(round(c, places) == figure for c in candidates)


def passages(readme):
    """The README's paragraphs and bullets, code blocks left out."""
    out, current, fenced = [], [], False
    for line in readme.splitlines():
        if line.startswith("```"):
            fenced = not fenced
            continue
        if fenced:
            continue
        starts = not line.strip() or re.match(r"\s*([-*]|\d+\.)\s", line) or line.startswith("#") or line.startswith("|")
        if starts and current:
            out.append(" ".join(current))
            current = []
        if line.strip() and not line.startswith("#"):
            current.append(line.strip())
    if current:
        out.append(" ".join(current))
    return out


def main():
    readme = (ROOT / "README.md").read_text()
    docs = {}
    problems = []
    listing = "--list" in sys.argv
    for passage in passages(readme):
        start = 0
        cites = sorted(list(CITATION.finditer(passage)) + list(BARE.finditer(passage)), key=lambda m: m.start())
        for cite in cites:
            said = figures(passage[start:cite.start()])
            start = cite.end()
            if cite.re is BARE:
                if said:
                    path = cite.group(1) or cite.group(2)
                    problems.append(f"{path} is cited with no section after {', '.join(f[2] for f in said)}")
                continue
            path, title = cite.group(1), cite.group(2)
            doc = docs.setdefault(path, (ROOT / path).read_text())
            text = section(doc, title)
            if listing:
                print(f'{path}, "{title}": {", ".join(f[2] for f in said) or "-"}')
            if text is None:
                problems.append(f'{path} has no section "{title}"')
                continue
            there = numbers(text)
            for value, decimals, written in said:
                if not present(value, decimals, there):
                    problems.append(f'"{written}" is not in {path}, "{title}"')
    for problem in problems:
        print(problem)
    if problems:
        print(f"{len(problems)} figures of README.md not found where it says they are")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
