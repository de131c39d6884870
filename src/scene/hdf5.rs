//! Zhu et al. 2017 HDF5 scene dumps (the files the paper trained on), read and written.
//!
//! Layout, all datasets at the root: `observation` (N,H,W,3) uint8, `graph` (N,4) integer in
//! the FILE action order MoveForward, RotateRight, RotateLeft, MoveBackward with -1 for a
//! blocked move, `location` (N,2) float (x, z), `rotation` (N,) degrees, optionally
//! `shortest_path_distance` (N,N) integer. Dumps differ in integer width and compression, so
//! every dataset is read through HDF5's type conversion rather than by exact dtype.
//!
//! The stored distances are only checked, never used: hausr recomputes them by BFS over the
//! graph, and [`read_checked`] reports when the file disagrees.

use std::fmt;
use std::path::Path;

use hdf5::types::{IntSize, TypeDescriptor};
use image::RgbImage;

use super::{Action, Pose, Scene, SceneError};

/// hausr's action for each column of a dump's `graph`.
const FILE_ACTIONS: [Action; 4] = [
    Action::MoveForward,
    Action::TurnRight,
    Action::TurnLeft,
    Action::MoveBackward,
];

/// The names the dumps' own code gives the `graph` columns, for error messages that match
/// what a user sees in h5py.
const FILE_ACTION_NAMES: [&str; 4] = ["MoveForward", "RotateRight", "RotateLeft", "MoveBackward"];

/// Upper bound on the decoded views. gzip lets a small upload declare a huge `observation`;
/// refusing before allocating keeps that from taking the process down.
const MAX_OBSERVATION_BYTES: u64 = 8 << 30;

/// `shortest_path_distance` is N², so it is compared a block of rows at a time.
const DISTANCE_BLOCK_VALUES: usize = 1 << 22;

/// Any stored distance at or above this (the forks' `1000`) means unreachable, as does any
/// negative one (the original `-1`).
const UNREACHABLE_AT: f64 = 1000.0;

/// What [`read_checked`] found beyond what a [`Scene`] holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Hdf5Report {
    pub distance_check: DistanceCheck,
}

impl Hdf5Report {
    /// A line for the user when the file's distances were overridden, `None` otherwise.
    pub fn warning(&self) -> Option<String> {
        match &self.distance_check {
            DistanceCheck::Disagreed { .. } => Some(self.distance_check.to_string()),
            _ => None,
        }
    }
}

/// How the file's `shortest_path_distance` compares with BFS over its `graph`.
#[derive(Debug, Clone, PartialEq)]
pub enum DistanceCheck {
    /// The file has no `shortest_path_distance`.
    Absent,
    /// Every pair agrees (unreachable conventions `-1` / `>= 1000` included).
    Agreed,
    /// `pairs` ordered pairs differ; the BFS distances are the ones hausr uses.
    Disagreed {
        pairs: u64,
        example: DistanceMismatch,
    },
}

/// One pair on which the file and BFS differ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistanceMismatch {
    pub from: usize,
    pub to: usize,
    /// The value stored in the file, as read.
    pub file: f64,
    /// The BFS distance, `None` when unreachable.
    pub bfs: Option<u32>,
}

impl fmt::Display for DistanceCheck {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DistanceCheck::Absent => write!(f, "no shortest_path_distance in the file"),
            DistanceCheck::Agreed => write!(f, "shortest_path_distance agrees with the graph"),
            DistanceCheck::Disagreed { pairs, example } => {
                let bfs = match example.bfs {
                    Some(d) => d.to_string(),
                    None => "unreachable".into(),
                };
                write!(
                    f,
                    "shortest_path_distance disagrees with the graph on {pairs} pairs \
                     (e.g. state {} to {}: file says {}, BFS says {bfs}); using BFS",
                    example.from, example.to, example.file
                )
            }
        }
    }
}

/// Reads a dump, naming it by its path in errors.
pub fn read(path: &Path) -> Result<Scene, SceneError> {
    read_named(path, &path.display().to_string())
}

/// Reads a dump from `path`, naming it `source` in errors and taking the scene name from
/// `source`'s stem (an upload spilled to a temporary file keeps its own name). A disagreeing
/// `shortest_path_distance` does not fail the read; use [`read_checked`] to learn of it.
pub fn read_named(path: &Path, source: &str) -> Result<Scene, SceneError> {
    read_checked(path, source).map(|(scene, _)| scene)
}

/// Reads and validates a dump and compares its stored distances with BFS over its graph.
pub fn read_checked(path: &Path, source: &str) -> Result<(Scene, Hdf5Report), SceneError> {
    // HDF5's own message for a missing file is a stack of library frames; the OS says it better.
    std::fs::metadata(path).map_err(|e| SceneError::io(source, e))?;
    let file = hdf5::File::open(path).map_err(|e| {
        SceneError::io(
            source,
            format!("cannot open as HDF5 (truncated or corrupt file?): {e}"),
        )
    })?;
    let reader = Reader {
        file: &file,
        source,
    };

    let graph = reader.dataset("graph")?;
    let count = reader.state_count(&graph)?;

    let observation = reader.dataset("observation")?;
    let location = reader.dataset("location")?;
    let rotation = reader.dataset("rotation")?;

    let (width32, height32) = reader.view_size(&observation, count)?;
    reader.pose_shapes(&location, &rotation, count)?;

    let next = read_graph(&reader, &graph, count)?;
    let headings = read_rotation(&reader, &rotation)?;
    reader.numeric("location", &location)?;
    let positions: Vec<f64> = reader.read_raw("location", &location)?;
    let poses: Vec<Pose> = positions
        .chunks_exact(2)
        .zip(headings)
        .map(|(xz, heading)| Pose {
            x: xz[0] as f32,
            z: xz[1] as f32,
            heading,
        })
        .collect();
    let views = read_observation(&reader, &observation, count, width32, height32)?;

    let name = Path::new(source)
        .file_stem()
        .or_else(|| path.file_stem())
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    let scene = Scene::new(source, name, poses, next, views).map_err(|e| match e {
        // Scene::new speaks of "views"; in a dump they are the `observation` dataset.
        SceneError::Invalid {
            file,
            field,
            state,
            reason,
        } if field == "views" => SceneError::Invalid {
            file,
            field: "observation".into(),
            state,
            reason,
        },
        other => other,
    })?;

    let distance_check = if file.link_exists("shortest_path_distance") {
        let stored = reader.dataset("shortest_path_distance")?;
        check_distances(&reader, &stored, &scene)?
    } else {
        DistanceCheck::Absent
    };
    Ok((scene, Hdf5Report { distance_check }))
}

/// The open file plus its display name, so every error says where it comes from.
struct Reader<'a> {
    file: &'a hdf5::File,
    source: &'a str,
}

impl Reader<'_> {
    /// The number of states: the rows of the `(N, 4)` `graph`.
    fn state_count(&self, graph: &hdf5::Dataset) -> Result<usize, SceneError> {
        let graph_shape = graph.shape();
        if graph_shape.len() != 2 || graph_shape[1] != 4 {
            return Err(self.invalid(
                "graph",
                None,
                format!("shape {graph_shape:?}, expected (N, 4)"),
            ));
        }
        let count = graph_shape[0];
        if count == 0 {
            return Err(self.invalid("graph", None, "the scene has no states"));
        }
        if count >= usize::from(super::UNREACHABLE) {
            return Err(self.invalid(
                "graph",
                None,
                format!(
                    "{count} states; at most {} are supported",
                    super::UNREACHABLE - 1
                ),
            ));
        }
        Ok(count)
    }

    /// The views' (width, height), from the `(N, height, width, 3)` `observation`.
    fn view_size(
        &self,
        observation: &hdf5::Dataset,
        count: usize,
    ) -> Result<(u32, u32), SceneError> {
        let obs_shape = observation.shape();
        if obs_shape.len() != 4 || obs_shape[3] != 3 {
            return Err(self.invalid(
                "observation",
                None,
                format!("shape {obs_shape:?}, expected (N, height, width, 3)"),
            ));
        }
        self.same_count("observation", obs_shape[0], count)?;
        let (height, width) = (obs_shape[1], obs_shape[2]);
        if height == 0 || width == 0 {
            return Err(self.invalid("observation", None, "the views are empty"));
        }
        let (Ok(width32), Ok(height32)) = (u32::try_from(width), u32::try_from(height)) else {
            return Err(self.invalid("observation", None, "the views are too large"));
        };
        Ok((width32, height32))
    }

    /// `location` is `(N, 2)` and `rotation` `(N,)`.
    fn pose_shapes(
        &self,
        location: &hdf5::Dataset,
        rotation: &hdf5::Dataset,
        count: usize,
    ) -> Result<(), SceneError> {
        let loc_shape = location.shape();
        if loc_shape.len() != 2 || loc_shape[1] != 2 {
            return Err(self.invalid(
                "location",
                None,
                format!("shape {loc_shape:?}, expected (N, 2)"),
            ));
        }
        self.same_count("location", loc_shape[0], count)?;

        let rot_shape = rotation.shape();
        // Some exporters keep a trailing unit axis; it carries the same numbers.
        if !(rot_shape.len() == 1 || (rot_shape.len() == 2 && rot_shape[1] == 1)) {
            return Err(self.invalid(
                "rotation",
                None,
                format!("shape {rot_shape:?}, expected (N,)"),
            ));
        }
        self.same_count("rotation", rot_shape[0], count)?;
        Ok(())
    }

    fn invalid(&self, field: &str, state: Option<usize>, reason: impl Into<String>) -> SceneError {
        SceneError::invalid(self.source, field, state, reason)
    }

    fn dataset(&self, name: &str) -> Result<hdf5::Dataset, SceneError> {
        if !self.file.link_exists(name) {
            return Err(self.invalid(
                name,
                None,
                "dataset missing (a scene dump needs observation, graph, location and rotation)",
            ));
        }
        self.file
            .dataset(name)
            .map_err(|e| self.invalid(name, None, format!("not a readable dataset: {e}")))
    }

    fn same_count(&self, name: &str, found: usize, count: usize) -> Result<(), SceneError> {
        if found == count {
            Ok(())
        } else {
            Err(self.invalid(name, None, format!("{found} states, but graph has {count}")))
        }
    }

    fn descriptor(&self, name: &str, ds: &hdf5::Dataset) -> Result<TypeDescriptor, SceneError> {
        ds.dtype()
            .and_then(|t| t.to_descriptor())
            .map_err(|e| self.invalid(name, None, format!("unreadable datatype: {e}")))
    }

    /// Fails unless the dataset holds plain integers, which HDF5 converts to any width.
    fn integer(&self, name: &str, ds: &hdf5::Dataset) -> Result<TypeDescriptor, SceneError> {
        let descriptor = self.descriptor(name, ds)?;
        match descriptor {
            TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) => Ok(descriptor),
            other => Err(self.invalid(
                name,
                None,
                format!("datatype {other}, expected an integer type"),
            )),
        }
    }

    fn numeric(&self, name: &str, ds: &hdf5::Dataset) -> Result<TypeDescriptor, SceneError> {
        let descriptor = self.descriptor(name, ds)?;
        match descriptor {
            TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_) | TypeDescriptor::Float(_) => {
                Ok(descriptor)
            }
            other => Err(self.invalid(
                name,
                None,
                format!("datatype {other}, expected a numeric type"),
            )),
        }
    }

    fn read_raw<T: hdf5::H5Type>(
        &self,
        name: &str,
        ds: &hdf5::Dataset,
    ) -> Result<Vec<T>, SceneError> {
        ds.read_raw::<T>()
            .map_err(|e| self.invalid(name, None, format!("cannot read (corrupt file?): {e}")))
    }
}

fn read_graph(
    reader: &Reader<'_>,
    graph: &hdf5::Dataset,
    count: usize,
) -> Result<Vec<[Option<u32>; 4]>, SceneError> {
    reader.integer("graph", graph)?;
    let values: Vec<i64> = reader.read_raw("graph", graph)?;
    let mut next = Vec::with_capacity(count);
    for (state, row) in values.chunks_exact(4).enumerate() {
        let mut mapped = [None; 4];
        for (column, &target) in row.iter().enumerate() {
            if target == -1 {
                continue;
            }
            if target < -1 || target >= count as i64 {
                return Err(reader.invalid(
                    "graph",
                    Some(state),
                    format!(
                        "{} (column {column}) leads to {target}, out of range: expected -1 \
                         (blocked) or a state in 0..{count}",
                        FILE_ACTION_NAMES[column]
                    ),
                ));
            }
            mapped[FILE_ACTIONS[column].index()] = Some(target as u32);
        }
        next.push(mapped);
    }
    Ok(next)
}

/// Headings as multiples of 90 normalised to 0..360; float dumps carry rounding noise, so
/// anything within 1e-3 of a multiple counts as it.
fn read_rotation(reader: &Reader<'_>, rotation: &hdf5::Dataset) -> Result<Vec<u16>, SceneError> {
    reader.numeric("rotation", rotation)?;
    let degrees: Vec<f64> = reader.read_raw("rotation", rotation)?;
    degrees
        .iter()
        .enumerate()
        .map(|(state, &d)| {
            let quarter = (d / 90.0).round();
            if !d.is_finite() || (d - quarter * 90.0).abs() > 1e-3 {
                return Err(reader.invalid(
                    "rotation",
                    Some(state),
                    format!("heading {d} is not a multiple of 90 degrees (0, 90, 180, 270)"),
                ));
            }
            Ok(((quarter as i64).rem_euclid(4) * 90) as u16)
        })
        .collect()
}

fn read_observation(
    reader: &Reader<'_>,
    observation: &hdf5::Dataset,
    count: usize,
    width: u32,
    height: u32,
) -> Result<Vec<RgbImage>, SceneError> {
    let per_view = width as usize * height as usize * 3;
    let descriptor = reader.integer("observation", observation)?;
    let element = match descriptor {
        TypeDescriptor::Unsigned(IntSize::U1) => 1,
        _ => 2,
    };
    let total = (count as u64)
        .saturating_mul(per_view as u64)
        .saturating_mul(element);
    if total > MAX_OBSERVATION_BYTES {
        return Err(SceneError::TooLarge {
            file: reader.source.into(),
            what: format!("observation ({count} views of {width}x{height})"),
            limit: MAX_OBSERVATION_BYTES,
        });
    }
    let pixels: Vec<u8> = if element == 1 {
        reader.read_raw("observation", observation)?
    } else {
        // HDF5 saturates on narrowing, so reading wider types straight into u8 would turn 300
        // into 255 silently. i16 saturates outside 0..=255 on both sides, which is detectable.
        let wide: Vec<i16> = reader.read_raw("observation", observation)?;
        if let Some(at) = wide.iter().position(|v| !(0..=255).contains(v)) {
            return Err(reader.invalid(
                "observation",
                Some(at / per_view),
                format!(
                    "pixel value {} outside 0..=255 (datatype {descriptor})",
                    wide[at]
                ),
            ));
        }
        wide.into_iter().map(|v| v as u8).collect()
    };
    if pixels.len() != count * per_view {
        return Err(reader.invalid(
            "observation",
            None,
            format!("read {} bytes, expected {}", pixels.len(), count * per_view),
        ));
    }
    Ok(pixels
        .chunks_exact(per_view)
        .map(|chunk| {
            RgbImage::from_raw(width, height, chunk.to_vec())
                .expect("chunk length is width * height * 3")
        })
        .collect())
}

fn check_distances(
    reader: &Reader<'_>,
    stored: &hdf5::Dataset,
    scene: &Scene,
) -> Result<DistanceCheck, SceneError> {
    const NAME: &str = "shortest_path_distance";
    let count = scene.len();
    let shape = stored.shape();
    if shape != [count, count] {
        return Err(reader.invalid(
            NAME,
            None,
            format!("shape {shape:?}, expected ({count}, {count})"),
        ));
    }
    reader.numeric(NAME, stored)?;
    let rows_per_block = (DISTANCE_BLOCK_VALUES / count).max(1);
    let mut pairs = 0u64;
    let mut example = None;
    let mut start = 0;
    while start < count {
        let end = (start + rows_per_block).min(count);
        let block = stored
            .read_slice_2d::<f64, _>((start..end, ..))
            .map_err(|e| reader.invalid(NAME, None, format!("cannot read (corrupt file?): {e}")))?;
        for (offset, &value) in block.iter().enumerate() {
            let (from, to) = (start + offset / count, offset % count);
            let file = if !(0.0..UNREACHABLE_AT).contains(&value) {
                None
            } else {
                Some(value)
            };
            let bfs = scene.distance(from, to);
            if file != bfs.map(f64::from) {
                pairs += 1;
                example.get_or_insert(DistanceMismatch {
                    from,
                    to,
                    file: value,
                    bfs,
                });
            }
        }
        start = end;
    }
    Ok(match example {
        None => DistanceCheck::Agreed,
        Some(example) => DistanceCheck::Disagreed { pairs, example },
    })
}

/// Writes `scene` in the Zhu et al. layout (views gzip-compressed, one chunk per state),
/// atomically: into a temporary file beside `path`, renamed into place once complete.
pub fn write(scene: &Scene, path: &Path) -> Result<(), SceneError> {
    let target = path.display().to_string();
    let dir = match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir,
        _ => Path::new("."),
    };
    let temp = tempfile::Builder::new()
        .prefix(".hausr-")
        .suffix(".h5.tmp")
        .tempfile_in(dir)
        .map_err(|e| SceneError::io(&target, e))?;
    write_datasets(scene, temp.path()).map_err(|e| SceneError::io(&target, e))?;
    temp.persist(path)
        .map_err(|e| SceneError::io(&target, e.error))?;
    Ok(())
}

fn write_datasets(scene: &Scene, path: &Path) -> hdf5::Result<()> {
    let count = scene.len();
    let (width, height) = scene.view_size();
    let (width, height) = (width as usize, height as usize);
    let file = hdf5::File::create(path)?;

    let mut pixels = Vec::with_capacity(count * width * height * 3);
    for view in scene.views() {
        pixels.extend_from_slice(view.as_raw());
    }
    file.new_dataset::<u8>()
        .shape((count, height, width, 3))
        .chunk((1, height, width, 3))
        .deflate(4)
        .create("observation")?
        .write_raw(&pixels)?;
    drop(pixels);

    let mut graph = Vec::with_capacity(count * 4);
    for row in scene.transitions() {
        for action in FILE_ACTIONS {
            graph.push(row[action.index()].map_or(-1, |s| s as i32));
        }
    }
    file.new_dataset::<i32>()
        .shape((count, 4))
        .create("graph")?
        .write_raw(&graph)?;

    let location: Vec<f32> = scene.poses().iter().flat_map(|p| [p.x, p.z]).collect();
    file.new_dataset::<f32>()
        .shape((count, 2))
        .create("location")?
        .write_raw(&location)?;

    let rotation: Vec<f32> = scene.poses().iter().map(|p| f32::from(p.heading)).collect();
    file.new_dataset::<f32>()
        .shape((count,))
        .create("rotation")?
        .write_raw(&rotation)?;

    let mut distances = Vec::with_capacity(count * count);
    for from in 0..count {
        for to in 0..count {
            distances.push(scene.distance(from, to).map_or(-1, |d| d as i32));
        }
    }
    file.new_dataset::<i32>()
        .shape((count, count))
        .chunk((count.clamp(1, 256), count))
        .deflate(4)
        .create("shortest_path_distance")?
        .write_raw(&distances)?;

    file.close()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_columns_map_to_hausr_actions() {
        assert_eq!(FILE_ACTIONS[0], Action::MoveForward);
        assert_eq!(FILE_ACTIONS[1], Action::TurnRight);
        assert_eq!(FILE_ACTIONS[2], Action::TurnLeft);
        assert_eq!(FILE_ACTIONS[3], Action::MoveBackward);
        let mut seen: Vec<usize> = FILE_ACTIONS.iter().map(|a| a.index()).collect();
        seen.sort();
        assert_eq!(seen, vec![0, 1, 2, 3]);
    }

    #[test]
    fn disagreement_is_reported_as_a_warning() {
        let report = Hdf5Report {
            distance_check: DistanceCheck::Disagreed {
                pairs: 3,
                example: DistanceMismatch {
                    from: 1,
                    to: 2,
                    file: 5.0,
                    bfs: Some(4),
                },
            },
        };
        let warning = report.warning().unwrap();
        assert!(
            warning.contains("3 pairs") && warning.contains("state 1 to 2"),
            "{warning}"
        );
        let agreed = Hdf5Report {
            distance_check: DistanceCheck::Agreed,
        };
        assert_eq!(agreed.warning(), None);
    }
}
