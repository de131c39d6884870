// Small DOM and formatting helpers.

const SVG_NS = 'http://www.w3.org/2000/svg';

function setAttributes(el, attrs) {
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === null || value === undefined || value === false) continue;
    if (key === 'class') el.setAttribute('class', value);
    else if (key === 'text') el.textContent = value;
    else if (key === 'dataset') Object.assign(el.dataset, value);
    else if (key.startsWith('on') && typeof value === 'function') {
      el.addEventListener(key.slice(2), value);
    } else if (value === true) el.setAttribute(key, '');
    else el.setAttribute(key, String(value));
  }
}

function appendChildren(el, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : String(child));
  }
}

/** `h('a', {href: '#/jobs', class: 'x'}, 'text', otherNode)` */
export function h(tag, attrs, ...children) {
  const el = document.createElement(tag);
  setAttributes(el, attrs);
  appendChildren(el, children);
  return el;
}

export function s(tag, attrs, ...children) {
  const el = document.createElementNS(SVG_NS, tag);
  setAttributes(el, attrs);
  appendChildren(el, children);
  return el;
}

export function clear(el) {
  while (el.firstChild) el.firstChild.remove();
  return el;
}

/** Replaces el's children (null and false children are skipped). */
export function fill(el, ...children) {
  clear(el);
  appendChildren(el, children);
  return el;
}

export function shortId(id) {
  return id ? String(id).slice(0, 8) : '—';
}

/** A number for people: thousands separated, a few significant digits for small values. */
export function fmtNumber(value, digits = 3) {
  if (value === null || value === undefined || Number.isNaN(value)) return '—';
  const n = Number(value);
  if (!Number.isFinite(n)) return '—';
  if (Number.isInteger(n) && Math.abs(n) >= 1) return n.toLocaleString('en-US');
  const abs = Math.abs(n);
  if (abs >= 1000) return Math.round(n).toLocaleString('en-US');
  if (abs >= 100) return n.toFixed(1);
  if (abs === 0) return '0';
  if (abs < 0.001) return n.toExponential(1);
  return Number(n.toPrecision(digits)).toString();
}

export function fmtPercent(fraction) {
  if (fraction === null || fraction === undefined || !Number.isFinite(Number(fraction))) return '—';
  return `${Math.round(Number(fraction) * 100)}%`;
}

/** 75 → "1m 15s"; 4000 → "1h 06m". */
export function fmtDuration(seconds) {
  if (seconds === null || seconds === undefined || !Number.isFinite(seconds) || seconds < 0) return '—';
  const total = Math.round(seconds);
  const h = Math.floor(total / 3600);
  const m = Math.floor((total % 3600) / 60);
  const sec = total % 60;
  if (h > 0) return `${h}h ${String(m).padStart(2, '0')}m`;
  if (m > 0) return `${m}m ${String(sec).padStart(2, '0')}s`;
  return `${sec}s`;
}

export function fmtTime(iso) {
  if (!iso) return '—';
  const date = new Date(iso);
  if (Number.isNaN(date.getTime())) return iso;
  return date.toLocaleString(undefined, {
    year: 'numeric',
    month: 'short',
    day: 'numeric',
    hour: '2-digit',
    minute: '2-digit',
  });
}

export function timeElement(iso) {
  return h('time', { datetime: iso || undefined, title: iso || undefined }, fmtTime(iso));
}

export function fmtBytes(bytes) {
  if (!Number.isFinite(bytes)) return '—';
  const units = ['B', 'KiB', 'MiB', 'GiB'];
  let value = bytes;
  let unit = 0;
  while (value >= 1024 && unit < units.length - 1) {
    value /= 1024;
    unit += 1;
  }
  return `${unit === 0 ? value : value.toFixed(1)} ${units[unit]}`;
}

export function fmtPose(pose) {
  if (!pose) return '';
  return `x ${Number(pose.x).toFixed(1)} m, z ${Number(pose.z).toFixed(1)} m, ${pose.heading}°`;
}

const ACTIVE = new Set(['queued', 'running']);

export function isActive(job) {
  return ACTIVE.has(job.status);
}

export function statusBadge(status, extra) {
  return h('span', { class: `badge status-${status}` }, extra || status);
}

/** Seconds a job has run (or waited, while queued). */
export function elapsedSeconds(job, now = Date.now()) {
  const start = job.started_at || (job.status === 'queued' ? job.created_at : null);
  if (!start) return null;
  const end = job.finished_at ? Date.parse(job.finished_at) : now;
  return Math.max(0, (end - Date.parse(start)) / 1000);
}

/** Seconds left of a running job, from its frames/s or, failing that, its pace so far. */
export function remainingSeconds(job, now = Date.now()) {
  if (job.status !== 'running') return null;
  const left = Math.max(0, (job.total_steps || 0) - (job.step || 0));
  if (job.frames_per_second > 0) return left / job.frames_per_second;
  const elapsed = elapsedSeconds(job, now);
  if (job.progress > 0 && elapsed) return (elapsed * (1 - job.progress)) / job.progress;
  return null;
}

export function link(href, text, attrs = {}) {
  return h('a', { href, ...attrs }, text);
}

/** A definition list from [label, value] pairs (values may be nodes). */
export function facts(pairs) {
  return h(
    'dl',
    { class: 'facts' },
    pairs
      .filter(([, value]) => value !== undefined)
      .map(([label, value]) => h('div', {}, h('dt', {}, label), h('dd', {}, value ?? '—'))),
  );
}

/** An inline error (role=alert) with the API's detail. */
export function errorBox(error, prefix) {
  const text = error && error.detail ? error.detail : String(error && error.message ? error.message : error);
  return h('div', { class: 'error-box', role: 'alert' }, prefix ? h('strong', {}, `${prefix}: `) : null, text);
}

let toastRegion = null;
/** A short message in the live region at the bottom of the page. */
export function toast(message, kind = 'info') {
  toastRegion = toastRegion || document.getElementById('toasts');
  const item = h('div', { class: `toast toast-${kind}` }, message);
  toastRegion.append(item);
  setTimeout(() => item.remove(), kind === 'error' ? 9000 : 4500);
}
