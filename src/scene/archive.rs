//! Native scene archives (`.zip`, `.tar.gz`): a `scene.json` manifest plus each state's images
//! (one, or from version 3 several: the best first).
//! The format is specified in `docs/scene-format.md`.
//!
//! Archives arrive as uploads, so reading assumes a hostile sender: names are checked before
//! anything is read (no absolute paths, `..`, backslashes, links), the entry count is taken
//! from the zip's own central directory (the zip crate folds duplicate names together, which
//! would hide them), and sizes are counted from the bytes actually decompressed, never from
//! headers, against the total and per-entry ratio [`Limits`]. Nothing is ever extracted to disk.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::io::{self, Cursor, Read, Seek, Write};
use std::path::Path;
use std::rc::Rc;

use image::{ImageEncoder, RgbImage};
use serde::{Deserialize, Serialize};

use super::{
    Action, Pose, Scene, SceneCamera, SceneError, SceneFormat, ViewFit, GRID_SIZE, HEADINGS,
};

/// Name of the manifest inside an archive.
pub const MANIFEST: &str = "scene.json";
/// Value of the manifest's `format` field.
pub const FORMAT: &str = "hausr-scene";
/// The newest manifest version this code reads and writes. Version 2 added `camera`, `capture`
/// and grids other than 0.5 m; version 3 each state's other views and every view's fit. A scene
/// is written at the oldest version that holds it.
pub const VERSION: u32 = 3;

/// Entries smaller than this are exempt from the ratio check: a short, repetitive
/// `scene.json` compresses far beyond any sane image ratio without being a bomb.
const RATIO_FLOOR_BYTES: u64 = 64 << 10;

/// Defences applied to every archive read.
#[derive(Debug, Clone)]
pub struct Limits {
    /// Largest archive accepted, compressed.
    pub max_input_bytes: u64,
    /// Most entries (files and directories) an archive may list.
    pub max_entries: usize,
    /// Most bytes all entries may decompress to together; also bounds the decoded views.
    pub max_total_uncompressed: u64,
    /// Most an entry may expand relative to its compressed size (for tar.gz: the whole stream).
    pub max_ratio: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_input_bytes: 512 << 20,
            max_entries: 20_000,
            max_total_uncompressed: 2 << 30,
            max_ratio: 200,
        }
    }
}

/// `scene.json` as written. Reading goes through [`ManifestRead`] so that each state can be
/// checked on its own and errors can name `states[i]`.
#[derive(Serialize)]
struct Manifest<'a> {
    format: &'a str,
    version: u32,
    name: &'a str,
    grid_size: f32,
    view: ViewSize,
    #[serde(skip_serializing_if = "Option::is_none")]
    camera: Option<SceneCamera>,
    #[serde(skip_serializing_if = "Option::is_none")]
    capture: Option<&'a serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    view_count: Option<u64>,
    actions: Vec<&'static str>,
    states: Vec<StateEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestRead {
    // Required here so serde reports them missing; their values are checked on the raw JSON.
    #[allow(dead_code)]
    format: String,
    version: u32,
    name: String,
    grid_size: f64,
    view: ViewSize,
    #[serde(default)]
    camera: Option<SceneCamera>,
    #[serde(default)]
    capture: Option<serde_json::Value>,
    /// Version 3: views of all states together, which the states' lists must add up to.
    #[serde(default)]
    view_count: Option<u64>,
    actions: Vec<String>,
    states: Vec<serde_json::Value>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ViewSize {
    width: u32,
    height: u32,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StateEntry {
    id: u64,
    x: f32,
    z: f32,
    // Signed and wide so a bad value gets our message rather than serde's.
    heading: i64,
    view: String,
    next: Vec<Option<i64>>,
    /// Version 3: how the best view fits the state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fit: Option<ViewFit>,
    /// Version 3: the state's other views, best first.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    more_views: Vec<MoreView>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MoreView {
    view: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fit: Option<ViewFit>,
}

/// A state as read: its pose, its row of the graph, its views (best first) and their fits.
struct StateRead {
    pose: Pose,
    row: [Option<u32>; Action::COUNT],
    views: Vec<RgbImage>,
    fits: Option<Vec<ViewFit>>,
}

/// Reads a native archive (zip or tar.gz, told apart by content) held in memory. `source`
/// names it in errors.
pub fn read_bytes(source: &str, bytes: &[u8], limits: &Limits) -> Result<Scene, SceneError> {
    if bytes.len() as u64 > limits.max_input_bytes {
        return Err(SceneError::TooLarge {
            file: source.into(),
            what: "archive".into(),
            limit: limits.max_input_bytes,
        });
    }
    let entries = match SceneFormat::sniff(bytes) {
        Some(SceneFormat::Zip) => zip_entries(source, bytes, limits)?,
        Some(SceneFormat::TarGz) => tar_gz_entries(source, bytes, limits)?,
        _ => {
            return Err(SceneError::UnknownFormat {
                file: source.into(),
            })
        }
    };
    scene_from_entries(source, &entries, limits)
}

/// Reads the files of an archive (zip or tar.gz, told apart by content) under the same checks
/// and limits as a scene archive, without interpreting them: a capture's folder.
pub fn read_files(
    source: &str,
    bytes: &[u8],
    limits: &Limits,
) -> Result<super::capture::Files, SceneError> {
    if bytes.len() as u64 > limits.max_input_bytes {
        return Err(SceneError::TooLarge {
            file: source.into(),
            what: "archive".into(),
            limit: limits.max_input_bytes,
        });
    }
    match SceneFormat::sniff(bytes) {
        Some(SceneFormat::Zip) => zip_entries(source, bytes, limits),
        Some(SceneFormat::TarGz) => tar_gz_entries(source, bytes, limits),
        _ => Err(SceneError::UnknownFormat {
            file: source.into(),
        }),
    }
}

/// Whether archive files hold a native scene (a `scene.json` at the root or under one folder).
pub fn holds_manifest(files: &super::capture::Files) -> bool {
    files.keys().any(|name| {
        name == MANIFEST
            || name
                .split_once('/')
                .is_some_and(|(_, rest)| rest == MANIFEST)
    })
}

/// Checks an entry name and returns it normalised (`./` and empty components dropped), or
/// `None` for the archive root itself.
fn entry_name(source: &str, raw: &str) -> Result<Option<String>, SceneError> {
    let unsafe_entry = |why: &str| SceneError::UnsafeArchive {
        file: source.into(),
        reason: format!("entry {raw:?}: {why}"),
    };
    if raw.contains('\\') {
        return Err(unsafe_entry("backslash in path"));
    }
    if raw.contains('\0') {
        return Err(unsafe_entry("NUL in path"));
    }
    if raw.starts_with('/') {
        return Err(unsafe_entry("absolute path"));
    }
    let bytes = raw.as_bytes();
    if bytes.len() >= 2 && bytes[1] == b':' && bytes[0].is_ascii_alphabetic() {
        return Err(unsafe_entry("absolute path (drive letter)"));
    }
    let mut parts = Vec::new();
    for part in raw.split('/') {
        match part {
            "" | "." => {}
            ".." => return Err(unsafe_entry("`..` leads outside the archive")),
            part => parts.push(part),
        }
    }
    Ok((!parts.is_empty()).then(|| parts.join("/")))
}

/// Files of an archive by normalised name.
type Entries = BTreeMap<String, Vec<u8>>;

fn insert_entry(
    source: &str,
    entries: &mut Entries,
    name: String,
    data: Vec<u8>,
) -> Result<(), SceneError> {
    if entries.contains_key(&name) {
        return Err(SceneError::invalid(
            source,
            name,
            None,
            "duplicate entry: the archive holds two files by this name",
        ));
    }
    entries.insert(name, data);
    Ok(())
}

fn too_many_entries(source: &str, found: usize, limits: &Limits) -> SceneError {
    SceneError::UnsafeArchive {
        file: source.into(),
        reason: format!(
            "{found} entries, more than the limit of {}",
            limits.max_entries
        ),
    }
}

fn total_too_large(source: &str, limits: &Limits) -> SceneError {
    SceneError::TooLarge {
        file: source.into(),
        what: "total uncompressed size".into(),
        limit: limits.max_total_uncompressed,
    }
}

/// Most bytes something `compressed` bytes long may expand to.
fn ratio_cap(compressed: u64, limits: &Limits) -> u64 {
    compressed
        .max(1)
        .saturating_mul(limits.max_ratio)
        .max(RATIO_FLOOR_BYTES)
}

fn read_u16(bytes: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes(bytes.get(at..at + 2)?.try_into().ok()?))
}

fn read_u32(bytes: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(bytes.get(at..at + 4)?.try_into().ok()?))
}

/// Raw names in the zip's central directory, in order, duplicates kept. `None` when the
/// directory cannot be walked here (zip64, data before the archive); the zip crate still
/// reads those, only without the duplicate check.
fn central_directory_names(bytes: &[u8]) -> Option<Vec<&[u8]>> {
    const EOCD_LEN: usize = 22;
    let last = bytes.len().checked_sub(EOCD_LEN)?;
    let first = last.saturating_sub(u16::MAX as usize);
    let eocd = (first..=last)
        .rev()
        .find(|&at| bytes[at..at + 4] == *b"PK\x05\x06")?;
    let count = read_u16(bytes, eocd + 10)?;
    let offset = read_u32(bytes, eocd + 16)?;
    if count == u16::MAX || offset == u32::MAX {
        return None;
    }
    let mut at = offset as usize;
    let mut names = Vec::with_capacity(usize::from(count));
    for _ in 0..count {
        if bytes.get(at..at + 4)? != b"PK\x01\x02" {
            return None;
        }
        let name_len = usize::from(read_u16(bytes, at + 28)?);
        let extra_len = usize::from(read_u16(bytes, at + 30)?);
        let comment_len = usize::from(read_u16(bytes, at + 32)?);
        names.push(bytes.get(at + 46..at + 46 + name_len)?);
        at += 46 + name_len + extra_len + comment_len;
    }
    Some(names)
}

fn zip_entries(source: &str, bytes: &[u8], limits: &Limits) -> Result<Entries, SceneError> {
    if let Some(names) = central_directory_names(bytes) {
        if names.len() > limits.max_entries {
            return Err(too_many_entries(source, names.len(), limits));
        }
        let mut seen = std::collections::HashSet::with_capacity(names.len());
        for name in names {
            if !seen.insert(name) {
                return Err(SceneError::invalid(
                    source,
                    String::from_utf8_lossy(name),
                    None,
                    "duplicate entry: the archive holds two files by this name",
                ));
            }
        }
    }
    let mut archive = zip::ZipArchive::new(Cursor::new(bytes))
        .map_err(|e| SceneError::io(source, format!("not a readable zip archive: {e}")))?;
    if archive.len() > limits.max_entries {
        return Err(too_many_entries(source, archive.len(), limits));
    }
    // Names first, so a traversal attempt is refused before any decompression.
    for index in 0..archive.len() {
        if let Some(raw) = archive.name_for_index(index) {
            entry_name(source, raw)?;
        }
    }
    let mut entries = Entries::new();
    let mut total = 0u64;
    for index in 0..archive.len() {
        let mut file = archive
            .by_index(index)
            .map_err(|e| SceneError::io(source, format!("zip entry {index}: {e}")))?;
        let raw = file.name().to_string();
        let Some(name) = entry_name(source, &raw)? else {
            continue;
        };
        if file.is_dir() {
            continue;
        }
        if file.is_symlink() {
            return Err(SceneError::UnsafeArchive {
                file: source.into(),
                reason: format!("entry {raw:?}: symbolic links are not allowed"),
            });
        }
        let left = limits.max_total_uncompressed.saturating_sub(total);
        let cap = ratio_cap(file.compressed_size(), limits);
        let mut data = Vec::with_capacity(file.size().min(left).min(cap).min(64 << 20) as usize);
        (&mut file)
            .take(left.min(cap).saturating_add(1))
            .read_to_end(&mut data)
            .map_err(|e| {
                SceneError::invalid(source, &raw, None, format!("cannot decompress: {e}"))
            })?;
        let read = data.len() as u64;
        if read > left {
            return Err(total_too_large(source, limits));
        }
        if read > cap {
            return Err(SceneError::UnsafeArchive {
                file: source.into(),
                reason: format!(
                    "entry {raw:?} expands from {} to more than {cap} bytes, beyond the ratio \
                     limit of {} (archive bomb?)",
                    file.compressed_size(),
                    limits.max_ratio
                ),
            });
        }
        total += read;
        insert_entry(source, &mut entries, name, data)?;
    }
    Ok(entries)
}

/// Which limit a [`Budgeted`] reader ran into.
#[derive(Clone, Copy, PartialEq)]
enum Exceeded {
    Nothing,
    Total,
    Ratio,
}

/// Counts decompressed bytes as tar reads them and fails the read once a limit is passed; the
/// tar reader owns it, so what happened is reported through `exceeded`.
struct Budgeted<R> {
    inner: R,
    read: u64,
    total_limit: u64,
    ratio_limit: u64,
    exceeded: Rc<Cell<Exceeded>>,
}

impl<R: Read> Read for Budgeted<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read += n as u64;
        let exceeded = if self.read > self.total_limit {
            Exceeded::Total
        } else if self.read > self.ratio_limit {
            Exceeded::Ratio
        } else {
            return Ok(n);
        };
        self.exceeded.set(exceeded);
        Err(io::Error::other("decompression limit exceeded"))
    }
}

fn tar_gz_entries(source: &str, bytes: &[u8], limits: &Limits) -> Result<Entries, SceneError> {
    let exceeded = Rc::new(Cell::new(Exceeded::Nothing));
    let ratio_limit = ratio_cap(bytes.len() as u64, limits);
    let reader = Budgeted {
        inner: flate2::read::GzDecoder::new(bytes),
        read: 0,
        // tar headers and padding count too; they are part of what a bomb would inflate.
        total_limit: limits.max_total_uncompressed,
        ratio_limit,
        exceeded: Rc::clone(&exceeded),
    };
    let fail = |e: io::Error, what: &str| match exceeded.get() {
        Exceeded::Total => total_too_large(source, limits),
        Exceeded::Ratio => SceneError::UnsafeArchive {
            file: source.into(),
            reason: format!(
                "expands from {} to more than {ratio_limit} bytes, beyond the ratio limit of {} \
                 (archive bomb?)",
                bytes.len(),
                limits.max_ratio
            ),
        },
        Exceeded::Nothing => SceneError::io(source, format!("corrupt tar.gz ({what}): {e}")),
    };
    let mut archive = tar::Archive::new(reader);
    let mut entries = Entries::new();
    let mut count = 0usize;
    for entry in archive.entries().map_err(|e| fail(e, "header"))? {
        let mut entry = entry.map_err(|e| fail(e, "header"))?;
        count += 1;
        if count > limits.max_entries {
            return Err(too_many_entries(source, count, limits));
        }
        let raw = String::from_utf8_lossy(&entry.path_bytes()).into_owned();
        let Some(name) = entry_name(source, &raw)? else {
            continue;
        };
        let kind = entry.header().entry_type();
        if kind.is_dir() {
            continue;
        }
        if kind.is_symlink() || kind.is_hard_link() {
            return Err(SceneError::UnsafeArchive {
                file: source.into(),
                reason: format!("entry {raw:?}: links are not allowed"),
            });
        }
        if !(kind.is_file() || kind.is_contiguous()) {
            return Err(SceneError::UnsafeArchive {
                file: source.into(),
                reason: format!("entry {raw:?}: not a regular file ({kind:?})"),
            });
        }
        let mut data = Vec::new();
        entry.read_to_end(&mut data).map_err(|e| fail(e, &raw))?;
        insert_entry(source, &mut entries, name, data)?;
    }
    Ok(entries)
}

/// Where `scene.json` is: at the root, or inside the one top-level folder an archive made by
/// zipping a directory has. Returns the prefix view paths are relative to.
fn manifest_root(source: &str, entries: &Entries) -> Result<String, SceneError> {
    if entries.contains_key(MANIFEST) {
        return Ok(String::new());
    }
    let nested: Vec<&String> = entries
        .keys()
        .filter(|name| {
            name.strip_suffix(MANIFEST)
                .and_then(|dir| dir.strip_suffix('/'))
                .is_some_and(|dir| !dir.is_empty() && !dir.contains('/'))
        })
        .collect();
    match nested.as_slice() {
        [one] => Ok(one[..one.len() - MANIFEST.len()].to_string()),
        _ => Err(SceneError::invalid(
            source,
            MANIFEST,
            None,
            "missing: the archive has no scene.json at its root",
        )),
    }
}

/// Where a manifest's errors point: the archive, and the manifest inside it.
struct ManifestPlace<'a> {
    source: &'a str,
    /// The folder the manifest sits in (empty, or ending in `/`).
    root: String,
    name: String,
}

impl ManifestPlace<'_> {
    fn field(&self, path: &str) -> String {
        format!("{}: {path}", self.name)
    }

    fn invalid(&self, path: &str, state: Option<usize>, reason: String) -> SceneError {
        SceneError::invalid(self.source, self.field(path), state, reason)
    }
}

fn scene_from_entries(
    source: &str,
    entries: &Entries,
    limits: &Limits,
) -> Result<Scene, SceneError> {
    let root = manifest_root(source, entries)?;
    let place = ManifestPlace {
        source,
        name: format!("{root}{MANIFEST}"),
        root,
    };
    let manifest = read_manifest(&place, entries)?;
    let columns = check_manifest(&place, &manifest, limits)?;
    let count = manifest.states.len();
    let mut poses = Vec::with_capacity(count);
    let mut next = Vec::with_capacity(count);
    let mut views = Vec::with_capacity(count);
    let mut more = Vec::with_capacity(count);
    let mut fits = Vec::with_capacity(count);
    for (index, value) in manifest.states.iter().enumerate() {
        let state = read_state(&place, &manifest, &columns, entries, index, value)?;
        poses.push(state.pose);
        next.push(state.row);
        let mut state_views = state.views.into_iter();
        views.push(state_views.next().expect("a state has its best view"));
        more.push(state_views.collect::<Vec<_>>());
        fits.push(state.fits);
    }
    let total: usize = count + more.iter().map(Vec::len).sum::<usize>();
    if let Some(claimed) = manifest.view_count {
        if claimed != total as u64 {
            return Err(place.invalid(
                "view_count",
                None,
                format!("{claimed}, but the states list {total} views"),
            ));
        }
    }
    let fitted = fits.iter().filter(|f| f.is_some()).count();
    if fitted != 0 && fitted != count {
        let state = fits
            .iter()
            .position(Option::is_none)
            .expect("some lack fits");
        return Err(place.invalid(
            &format!("states[{state}].fit"),
            Some(state),
            format!(
                "missing, but {fitted} of {count} states give their views' fits: all or none must"
            ),
        ));
    }
    let fits: Option<Vec<Vec<ViewFit>>> = fits.into_iter().collect();

    let scene = Scene::on_grid(
        source,
        manifest.name,
        poses,
        next,
        views,
        manifest.grid_size as f32,
    )
    .map_err(|e| match e {
        // Scene::new names its own fields; point at the manifest's instead.
        SceneError::Invalid {
            file,
            field: what,
            state: Some(state),
            reason,
        } => {
            let path = match what.as_str() {
                "rotation" => ".heading",
                "graph" => ".next",
                "views" => ".view",
                _ => "",
            };
            SceneError::Invalid {
                file,
                field: place.field(&format!("states[{state}]{path}")),
                state: Some(state),
                reason,
            }
        }
        other => other,
    })?;
    let scene = scene.with_more_views(source, more, fits)?;
    let scene = match manifest.camera {
        Some(camera) => scene.with_camera(source, camera).map_err(|e| match e {
            SceneError::Invalid { reason, .. } => place.invalid("camera", None, reason),
            other => other,
        })?,
        None => scene,
    };
    Ok(match manifest.capture {
        Some(report) => scene.with_capture_report(report),
        None => scene,
    })
}

/// The manifest parsed, once its format and version are ones this hausr reads.
fn read_manifest(place: &ManifestPlace, entries: &Entries) -> Result<ManifestRead, SceneError> {
    let (source, name) = (place.source, &place.name);
    let value: serde_json::Value = serde_json::from_slice(&entries[name])
        .map_err(|e| SceneError::invalid(source, name, None, format!("not valid JSON: {e}")))?;
    // Checked before the full parse so that a newer manifest is reported as such, not as a
    // list of unknown fields.
    match value.get("format").and_then(|f| f.as_str()) {
        Some(FORMAT) => {}
        other => {
            return Err(place.invalid(
                "format",
                None,
                format!("{other:?}, expected \"{FORMAT}\": not a hausr scene manifest"),
            ))
        }
    }
    if let Some(version) = value.get("version").and_then(|v| v.as_u64()) {
        if version == 0 || version > u64::from(VERSION) {
            return Err(place.invalid(
                "version",
                None,
                format!(
                    "version {version} is not supported; this hausr reads versions 1 to {VERSION}"
                ),
            ));
        }
    }
    serde_json::from_value(value)
        .map_err(|e| SceneError::invalid(source, name, None, e.to_string()))
}

/// The manifest's scene-wide fields checked; returns the hausr action of each `next` column.
fn check_manifest(
    place: &ManifestPlace,
    manifest: &ManifestRead,
    limits: &Limits,
) -> Result<[Action; Action::COUNT], SceneError> {
    if manifest.version == 1 && (manifest.grid_size - f64::from(GRID_SIZE)).abs() > 1e-6 {
        return Err(place.invalid(
            "grid_size",
            None,
            format!(
                "{} m, but version-1 scenes use a {GRID_SIZE} m grid (version 2 allows others)",
                manifest.grid_size
            ),
        ));
    }
    if manifest.version == 1 && (manifest.camera.is_some() || manifest.capture.is_some()) {
        return Err(place.invalid(
            "version",
            None,
            "`camera` and `capture` need version 2".into(),
        ));
    }
    if manifest.version < 3 && manifest.view_count.is_some() {
        return Err(place.invalid(
            "view_count",
            None,
            format!(
                "needs version 3 (the manifest says version {})",
                manifest.version
            ),
        ));
    }
    let grid = manifest.grid_size as f32;
    if !(grid.is_finite() && super::GRID_SIZE_RANGE.contains(&f64::from(grid))) {
        return Err(place.invalid(
            "grid_size",
            None,
            format!(
                "{} m; a grid must be {} to {} m",
                manifest.grid_size,
                super::GRID_SIZE_RANGE.start(),
                super::GRID_SIZE_RANGE.end()
            ),
        ));
    }
    if manifest.name.trim().is_empty() {
        return Err(place.invalid("name", None, "the scene name is empty".into()));
    }
    let ViewSize { width, height } = manifest.view;
    if width == 0 || height == 0 {
        return Err(place.invalid("view", None, format!("{width}x{height} is empty")));
    }
    let columns = action_columns(&manifest.actions)
        .map_err(|reason| place.invalid("actions", None, reason))?;

    let count = manifest.states.len();
    if count == 0 {
        return Err(place.invalid("states", None, "the scene has no states".into()));
    }
    // Other views count too; a manifest that lists them is bounded by what it lists.
    let listed: usize = manifest
        .states
        .iter()
        .map(|s| {
            1 + s
                .get("more_views")
                .and_then(|v| v.as_array())
                .map_or(0, Vec::len)
        })
        .sum();
    let count = listed;
    let pixels = (count as u64)
        .saturating_mul(u64::from(width))
        .saturating_mul(u64::from(height))
        .saturating_mul(3);
    if pixels > limits.max_total_uncompressed {
        return Err(SceneError::TooLarge {
            file: place.source.into(),
            what: format!("decoded views ({count} of {width}x{height})"),
            limit: limits.max_total_uncompressed,
        });
    }
    Ok(columns)
}

/// State `index` of the manifest: its pose, its row of the graph and its decoded views.
fn read_state(
    place: &ManifestPlace,
    manifest: &ManifestRead,
    columns: &[Action; Action::COUNT],
    entries: &Entries,
    index: usize,
    value: &serde_json::Value,
) -> Result<StateRead, SceneError> {
    let count = manifest.states.len();
    let at = |path: &str| format!("states[{index}]{path}");
    let invalid = |path: &str, reason: String| place.invalid(&at(path), Some(index), reason);
    let state = StateEntry::deserialize(value).map_err(|e| invalid("", e.to_string()))?;
    if state.id != index as u64 {
        return Err(invalid(
            ".id",
            format!(
                "id {}, expected {index}: ids must be 0..N in order",
                state.id
            ),
        ));
    }
    let heading = u16::try_from(state.heading)
        .ok()
        .filter(|h| HEADINGS.contains(h))
        .ok_or_else(|| {
            invalid(
                ".heading",
                format!("heading {} is not one of 0, 90, 180, 270", state.heading),
            )
        })?;
    if state.next.len() != Action::COUNT {
        return Err(invalid(
            ".next",
            format!(
                "{} entries, expected {} (one per action)",
                state.next.len(),
                Action::COUNT
            ),
        ));
    }
    let mut row = [None; Action::COUNT];
    for (column, target) in state.next.iter().enumerate() {
        let Some(target) = *target else { continue };
        if target < 0 || target >= count as i64 {
            return Err(invalid(
                ".next",
                format!(
                    "{} leads to {target}, out of range 0..{count} (null = blocked)",
                    manifest.actions[column]
                ),
            ));
        }
        row[columns[column].index()] = Some(target as u32);
    }
    if manifest.version < 3 && (state.fit.is_some() || !state.more_views.is_empty()) {
        let field = if state.fit.is_some() {
            ".fit"
        } else {
            ".more_views"
        };
        return Err(invalid(
            field,
            format!(
                "needs version 3 (the manifest says version {})",
                manifest.version
            ),
        ));
    }
    let mut views = vec![read_view(
        place,
        entries,
        index,
        &at(".view"),
        &state.view,
        manifest,
    )?];
    let mut fits = vec![state.fit];
    for (k, more) in state.more_views.iter().enumerate() {
        let path = at(&format!(".more_views[{k}]"));
        views.push(read_view(
            place,
            entries,
            index,
            &format!("{path}.view"),
            &more.view,
            manifest,
        )?);
        fits.push(more.fit);
    }
    let given = fits.iter().filter(|f| f.is_some()).count();
    if given != 0 && given != fits.len() {
        let k = fits
            .iter()
            .position(Option::is_none)
            .expect("some fit is missing");
        let path = if k == 0 {
            ".fit".to_string()
        } else {
            format!(".more_views[{}].fit", k - 1)
        };
        return Err(invalid(
            &path,
            format!(
                "missing, but {given} of the state's {} views give theirs: all or none must",
                fits.len()
            ),
        ));
    }
    for (k, fit) in fits.iter().enumerate() {
        if let Some(reason) = fit.and_then(|f| f.check().err()) {
            let path = if k == 0 {
                ".fit".to_string()
            } else {
                format!(".more_views[{}].fit", k - 1)
            };
            return Err(invalid(&path, reason));
        }
    }
    let pose = Pose {
        x: state.x,
        z: state.z,
        heading,
    };
    Ok(StateRead {
        pose,
        row,
        views,
        fits: fits.into_iter().collect(),
    })
}

/// The image at `path` (as the manifest's field `field` of state `index` gives it), decoded.
fn read_view(
    place: &ManifestPlace,
    entries: &Entries,
    index: usize,
    field: &str,
    path: &str,
    manifest: &ManifestRead,
) -> Result<RgbImage, SceneError> {
    let invalid = |reason: String| place.invalid(field, Some(index), reason);
    let view_path = entry_name(place.source, path)
        .map_err(|_| {
            invalid(format!(
                "{path:?} must be a relative path inside the archive"
            ))
        })?
        .ok_or_else(|| invalid("empty path".into()))?;
    let entry = format!("{}{view_path}", place.root);
    let Some(data) = entries.get(&entry) else {
        return Err(SceneError::invalid(
            place.source,
            &entry,
            Some(index),
            format!(
                "missing: {} refers to it, but the archive has no such entry",
                place.field(field)
            ),
        ));
    };
    let ViewSize { width, height } = manifest.view;
    decode_view(place.source, &entry, index, data, width, height)
}

/// For each position in the manifest's `actions`, the hausr action it names.
fn action_columns(actions: &[String]) -> Result<[Action; Action::COUNT], String> {
    let expected = || {
        Action::ALL
            .iter()
            .map(|a| a.name())
            .collect::<Vec<_>>()
            .join(", ")
    };
    if actions.len() != Action::COUNT {
        return Err(format!(
            "{} actions listed; expected all four: {}",
            actions.len(),
            expected()
        ));
    }
    let mut columns = [Action::MoveForward; Action::COUNT];
    for (column, name) in actions.iter().enumerate() {
        let action = Action::from_name(name)
            .ok_or_else(|| format!("unknown action {name:?}; expected {}", expected()))?;
        if columns[..column].contains(&action) {
            return Err(format!("action {name:?} listed twice"));
        }
        columns[column] = action;
    }
    Ok(columns)
}

fn decode_view(
    source: &str,
    entry: &str,
    state: usize,
    data: &[u8],
    width: u32,
    height: u32,
) -> Result<RgbImage, SceneError> {
    let bad = |reason: String| SceneError::invalid(source, entry, Some(state), reason);
    let reader = image::ImageReader::new(Cursor::new(data))
        .with_guessed_format()
        .map_err(|e| bad(format!("cannot read image: {e}")))?;
    match reader.format() {
        Some(image::ImageFormat::Png) | Some(image::ImageFormat::Jpeg) => {}
        _ => return Err(bad("not a PNG or JPEG image".into())),
    }
    // The header alone says the size; a view of the wrong size is refused before it is decoded,
    // which also keeps a tiny PNG that claims to be huge from being inflated.
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| bad(format!("cannot decode image: {e}")))?;
    if (w, h) != (width, height) {
        return Err(bad(format!(
            "image is {w}x{h}, but scene.json's view is {width}x{height}; all views must be that size"
        )));
    }
    let image =
        image::load_from_memory(data).map_err(|e| bad(format!("cannot decode image: {e}")))?;
    Ok(image.to_rgb8())
}

/// Where hausr puts view `view` of state `state` (0: its best); zero-padded so that name
/// order is state order.
fn view_entry(state: usize, view: usize) -> String {
    match view {
        0 => format!("views/{state:05}.png"),
        k => format!("views/{state:05}_{k}.png"),
    }
}

/// Every view with the entry hausr writes it to.
fn view_entries(scene: &Scene) -> impl Iterator<Item = (String, &RgbImage)> {
    (0..scene.len()).flat_map(move |state| {
        scene
            .state_views(state)
            .enumerate()
            .map(move |(k, view)| (view_entry(state, k), view))
    })
}

fn manifest_json(scene: &Scene) -> Result<Vec<u8>, SceneError> {
    let (width, height) = scene.view_size();
    let states = scene
        .poses()
        .iter()
        .zip(scene.transitions())
        .enumerate()
        .map(|(id, (pose, row))| {
            let fit = |k: usize| scene.view_fits(id).map(|fits| fits[k]);
            StateEntry {
                id: id as u64,
                x: pose.x,
                z: pose.z,
                heading: i64::from(pose.heading),
                view: view_entry(id, 0),
                next: row.iter().map(|s| s.map(i64::from)).collect(),
                fit: fit(0),
                more_views: (1..scene.view_count(id))
                    .map(|k| MoreView {
                        view: view_entry(id, k),
                        fit: fit(k),
                    })
                    .collect(),
            }
        })
        .collect();
    let needs_v3 = scene.has_more_views() || scene.view_fits(0).is_some();
    let needs_v2 = scene.grid_size() != GRID_SIZE
        || scene.camera().is_some()
        || scene.capture_report().is_some();
    let manifest = Manifest {
        format: FORMAT,
        version: match (needs_v3, needs_v2) {
            (true, _) => 3,
            (false, true) => 2,
            (false, false) => 1,
        },
        view_count: needs_v3.then_some(scene.total_views() as u64),
        name: scene.name(),
        grid_size: scene.grid_size(),
        view: ViewSize { width, height },
        camera: scene.camera(),
        capture: scene.capture_report(),
        actions: Action::ALL.iter().map(|a| a.name()).collect(),
        states,
    };
    let mut json = serde_json::to_vec_pretty(&manifest)
        .map_err(|e| SceneError::io(scene.name(), format!("cannot encode {MANIFEST}: {e}")))?;
    json.push(b'\n');
    Ok(json)
}

fn encode_png(view: &RgbImage) -> Result<Vec<u8>, String> {
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(
            view.as_raw(),
            view.width(),
            view.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| e.to_string())?;
    Ok(png)
}

fn write_zip_to<W: Write + Seek>(scene: &Scene, out: W, target: &str) -> Result<W, SceneError> {
    let fail = |e: &dyn std::fmt::Display| SceneError::io(target, e);
    let base = zip::write::SimpleFileOptions::default()
        .last_modified_time(zip::DateTime::default())
        .unix_permissions(0o644);
    let mut zip = zip::ZipWriter::new(out);
    zip.start_file(
        MANIFEST,
        base.compression_method(zip::CompressionMethod::Deflated),
    )
    .map_err(|e| fail(&e))?;
    zip.write_all(&manifest_json(scene)?)
        .map_err(|e| fail(&e))?;
    // PNG is compressed already; deflating it again costs time for nothing.
    let stored = base.compression_method(zip::CompressionMethod::Stored);
    for (entry, view) in view_entries(scene) {
        let png = encode_png(view).map_err(|e| fail(&e))?;
        zip.start_file(entry, stored).map_err(|e| fail(&e))?;
        zip.write_all(&png).map_err(|e| fail(&e))?;
    }
    zip.finish().map_err(|e| fail(&e))
}

fn write_tar_gz_to<W: Write>(scene: &Scene, out: W, target: &str) -> Result<W, SceneError> {
    let fail = |e: &dyn std::fmt::Display| SceneError::io(target, e);
    let gz = flate2::GzBuilder::new().write(out, flate2::Compression::default());
    let mut tar = tar::Builder::new(gz);
    let mut append = |name: &str, data: &[u8]| -> io::Result<()> {
        // Fixed metadata so the same scene always gives the same bytes.
        let mut header = tar::Header::new_ustar();
        header.set_size(data.len() as u64);
        header.set_mode(0o644);
        header.set_mtime(0);
        header.set_uid(0);
        header.set_gid(0);
        header.set_entry_type(tar::EntryType::Regular);
        tar.append_data(&mut header, name, data)
    };
    append(MANIFEST, &manifest_json(scene)?).map_err(|e| fail(&e))?;
    for (entry, view) in view_entries(scene) {
        let png = encode_png(view).map_err(|e| fail(&e))?;
        append(&entry, &png).map_err(|e| fail(&e))?;
    }
    let gz = tar.into_inner().map_err(|e| fail(&e))?;
    gz.finish().map_err(|e| fail(&e))
}

/// The scene as a zip archive in memory (for downloads).
pub fn write_zip_bytes(scene: &Scene) -> Result<Vec<u8>, SceneError> {
    Ok(write_zip_to(scene, Cursor::new(Vec::new()), scene.name())?.into_inner())
}

/// The scene as a gzip-compressed tar archive in memory.
pub fn write_tar_gz_bytes(scene: &Scene) -> Result<Vec<u8>, SceneError> {
    write_tar_gz_to(scene, Vec::new(), scene.name())
}

/// Whether `write` makes a tar.gz (by the file name) rather than a zip.
fn wants_tar_gz(path: &Path) -> bool {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    name.ends_with(".tar.gz") || name.ends_with(".tgz")
}

/// Writes the scene as a native archive: tar.gz when `path` ends in `.tar.gz` or `.tgz`, zip
/// otherwise. Atomic: written to a temporary file beside `path` and renamed into place, so a
/// reader never sees half an archive and a failure leaves any old file untouched.
pub fn write(scene: &Scene, path: &Path) -> Result<(), SceneError> {
    let target = path.display().to_string();
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    let mut temp = tempfile::Builder::new()
        .prefix(".hausr-")
        .suffix(".tmp")
        .tempfile_in(dir)
        .map_err(|e| SceneError::io(&target, e))?;
    {
        let file = io::BufWriter::new(temp.as_file_mut());
        let mut file = if wants_tar_gz(path) {
            write_tar_gz_to(scene, file, &target)?
        } else {
            write_zip_to(scene, file, &target)?
        };
        file.flush().map_err(|e| SceneError::io(&target, e))?;
    }
    temp.as_file()
        .sync_all()
        .map_err(|e| SceneError::io(&target, e))?;
    temp.persist(path)
        .map_err(|e| SceneError::io(&target, e.error))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entry_names_are_normalised_or_refused() {
        let ok = |raw: &str| entry_name("t", raw).unwrap();
        assert_eq!(ok("scene.json").as_deref(), Some("scene.json"));
        assert_eq!(ok("./views//a.png").as_deref(), Some("views/a.png"));
        assert_eq!(ok("./"), None);
        for bad in [
            "../x",
            "a/../../x",
            "/etc/passwd",
            "C:/x",
            "a\\b",
            "views/..",
        ] {
            let err = entry_name("t", bad).unwrap_err();
            assert!(
                matches!(err, SceneError::UnsafeArchive { .. }),
                "{bad}: {err}"
            );
            assert!(err.to_string().contains(&format!("{bad:?}")), "{err}");
        }
    }

    #[test]
    fn actions_may_come_in_any_order_but_all_four() {
        let names = |list: &[&str]| list.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let columns = action_columns(&names(&[
            "turn_right",
            "move_forward",
            "turn_left",
            "move_backward",
        ]))
        .unwrap();
        assert_eq!(columns[0], Action::TurnRight);
        assert_eq!(columns[1], Action::MoveForward);
        assert!(action_columns(&names(&[
            "move_forward",
            "move_forward",
            "turn_left",
            "turn_right"
        ]))
        .unwrap_err()
        .contains("twice"));
        assert!(
            action_columns(&names(&["move_forward", "jump", "turn_left", "turn_right"]))
                .unwrap_err()
                .contains("jump")
        );
        assert!(action_columns(&names(&["move_forward"])).is_err());
    }

    #[test]
    fn tar_gz_names_win_over_zip() {
        assert!(wants_tar_gz(Path::new("a/b.tar.gz")));
        assert!(wants_tar_gz(Path::new("B.TGZ")));
        assert!(!wants_tar_gz(Path::new("b.zip")));
        assert!(!wants_tar_gz(Path::new("tar.gz/b")));
    }
}
