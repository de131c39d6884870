//! Scenes: states on a 0.5 m grid, one first-person view each, and the transition table over
//! the four actions. Everything downstream (environment, training, the service) reads a
//! [`Scene`]; the submodules bring scenes in from files ([`hdf5`], [`archive`]), make them
//! ([`render`]) and describe them ([`inspect`]).

pub mod archive;
pub mod capture;
mod error;
pub(crate) mod graph;
pub mod hdf5;
pub mod inspect;
pub mod render;
pub mod walk;

use std::path::Path;
use std::sync::Arc;

pub use error::SceneError;
use image::RgbImage;
use serde::{Deserialize, Serialize};

/// Grid spacing of the built-in renderer's scenes and of every version-1 scene file, in metres.
/// A scene built from a capture may have another ([`Scene::grid_size`]).
pub const GRID_SIZE: f32 = 0.5;

/// Finest and coarsest grid a scene may have, metres.
pub const GRID_SIZE_RANGE: std::ops::RangeInclusive<f64> = 0.05..=5.0;

/// The camera a scene's views were taken with: what a robot's camera must match for the
/// policy to see what it learned from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneCamera {
    /// Horizontal field of view of every view, degrees.
    pub fov_degrees: f32,
    /// Height of the camera above the floor, metres (`None`: the capture could not tell).
    pub height_m: Option<f32>,
    /// Downward tilt of the viewing direction below the horizon, degrees.
    pub tilt_degrees: f32,
}

impl SceneCamera {
    /// Why the camera is not one a scene can have, if it is not.
    pub fn check(&self) -> Result<(), String> {
        let SceneCamera {
            fov_degrees,
            height_m,
            tilt_degrees,
        } = *self;
        if !(fov_degrees.is_finite() && fov_degrees > 0.0 && fov_degrees < 180.0) {
            return Err(format!(
                "fov_degrees {fov_degrees}: must be between 0 and 180"
            ));
        }
        if let Some(height_m) = height_m {
            if !(height_m.is_finite() && (0.0..=10.0).contains(&height_m)) {
                return Err(format!("height_m {height_m}: must be 0 to 10 metres"));
            }
        }
        if !(tilt_degrees.is_finite() && (-90.0..=90.0).contains(&tilt_degrees)) {
            return Err(format!("tilt_degrees {tilt_degrees}: must be -90 to 90"));
        }
        Ok(())
    }
}

/// The four actions of the paper. The discriminant is the index used everywhere in hausr
/// (transition tables, policy outputs, checkpoints); file formats with another order map to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Action {
    MoveForward = 0,
    MoveBackward = 1,
    TurnLeft = 2,
    TurnRight = 3,
}

impl Action {
    pub const ALL: [Action; 4] = [
        Action::MoveForward,
        Action::MoveBackward,
        Action::TurnLeft,
        Action::TurnRight,
    ];
    pub const COUNT: usize = 4;

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn from_index(index: usize) -> Option<Action> {
        Self::ALL.get(index).copied()
    }

    /// The snake_case name used in JSON and in `/act` answers.
    pub fn name(self) -> &'static str {
        match self {
            Action::MoveForward => "move_forward",
            Action::MoveBackward => "move_backward",
            Action::TurnLeft => "turn_left",
            Action::TurnRight => "turn_right",
        }
    }

    pub fn from_name(name: &str) -> Option<Action> {
        Self::ALL.into_iter().find(|a| a.name() == name)
    }

    /// What the action does on a grid of `grid_size` metres when it is not blocked (a blocked
    /// one does nothing): a move is one cell along the heading, a turn a quarter turn in
    /// place, as every scene's transitions and the built-in renderer take them.
    pub fn motion(self, grid_size: f32) -> Motion {
        let cell = f64::from(grid_size);
        let (forward_m, heading_change_degrees) = match self {
            Action::MoveForward => (cell, 0),
            Action::MoveBackward => (-cell, 0),
            Action::TurnLeft => (0.0, -90),
            Action::TurnRight => (0.0, 90),
        };
        Motion {
            action: self.name(),
            forward_m,
            heading_change_degrees,
            // REP 103 yaw is counter-clockwise; a scene's heading turns clockwise (0 faces +z,
            // 90 faces +x), so the two have opposite signs.
            yaw_change_rad: -f64::from(heading_change_degrees).to_radians(),
        }
    }
}

/// One action as a robot carries it out, from where it stands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Motion {
    pub action: &'static str,
    /// Metres along the robot's heading (negative: backwards), with no turn.
    pub forward_m: f64,
    /// Change of the scene's heading (clockwise seen from above): `turn_right` is +90.
    pub heading_change_degrees: i16,
    /// The same turn as a REP 103 yaw change (counter-clockwise, radians): `turn_left` is +π/2.
    pub yaw_change_rad: f64,
}

/// Where a state is: a grid position in metres and a heading in degrees (0, 90, 180 or 270).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub x: f32,
    pub z: f32,
    pub heading: u16,
}

impl Pose {
    /// Grid cell and heading as integers on a grid of `grid` metres, the identity of a state
    /// (two states with the same key are duplicates).
    pub fn key(&self, grid: f32) -> (i64, i64, u16) {
        (
            (self.x / grid).round() as i64,
            (self.z / grid).round() as i64,
            self.heading,
        )
    }
}

/// Headings a state may have.
pub const HEADINGS: [u16; 4] = [0, 90, 180, 270];

/// Marks an unreachable pair in [`Distances`].
pub const UNREACHABLE: u16 = u16::MAX;

/// All-pairs shortest-path lengths in steps, computed by BFS over the transition table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Distances {
    count: usize,
    steps: Vec<u16>,
}

impl Distances {
    /// BFS from every state. `next[s][a]` is the successor of `s` under `a` (`None` = blocked).
    pub fn compute(next: &[[Option<u32>; 4]]) -> Distances {
        let count = next.len();
        let mut steps = vec![UNREACHABLE; count * count];
        let mut queue = Vec::with_capacity(count);
        for source in 0..count {
            let row = &mut steps[source * count..(source + 1) * count];
            row[source] = 0;
            queue.clear();
            queue.push(source);
            graph::breadth_first(
                &mut queue,
                |state| next[state].iter().flatten().map(|&s| s as usize),
                |state, successor| {
                    let unseen = row[successor] == UNREACHABLE;
                    if unseen {
                        row[successor] = row[state] + 1;
                    }
                    unseen
                },
            );
        }
        Distances { count, steps }
    }

    /// Steps from `from` to `to`, or `None` when `to` cannot be reached.
    pub fn get(&self, from: usize, to: usize) -> Option<u32> {
        match self.steps[from * self.count + to] {
            UNREACHABLE => None,
            d => Some(u32::from(d)),
        }
    }

    /// Number of ordered pairs (from, to) with no path.
    pub fn unreachable_pairs(&self) -> usize {
        self.steps.iter().filter(|&&d| d == UNREACHABLE).count()
    }

    pub fn state_count(&self) -> usize {
        self.count
    }
}

/// How one of a state's views fits the state's exact pose, as a capture measured it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewFit {
    /// Distance of the camera from the cell's centre, metres.
    pub offset_m: f32,
    /// Degrees between the camera's heading and the state's, before it was turned to it.
    pub heading_error_degrees: f32,
    /// The frame's sharpness as the capture build scores it (variance of the Laplacian over
    /// the variance of the image), the least of a composed view's parts.
    pub sharpness: f32,
    /// Frames the view was made of: 1, or the parts of a composed view.
    pub frames: u32,
}

impl ViewFit {
    /// Why the fit is not one a view can have, if it is not.
    pub fn check(&self) -> Result<(), String> {
        let ViewFit {
            offset_m,
            heading_error_degrees,
            sharpness,
            frames,
        } = *self;
        if !(offset_m.is_finite() && offset_m >= 0.0) {
            return Err(format!(
                "offset_m {offset_m}: must be a distance of 0 or more"
            ));
        }
        if !(heading_error_degrees.is_finite() && (0.0..=180.0).contains(&heading_error_degrees)) {
            return Err(format!(
                "heading_error_degrees {heading_error_degrees}: must be 0 to 180"
            ));
        }
        if !(sharpness.is_finite() && sharpness >= 0.0) {
            return Err(format!("sharpness {sharpness}: must be 0 or more"));
        }
        if frames == 0 {
            return Err("frames 0: a view is made of at least one frame".into());
        }
        Ok(())
    }
}

/// A validated scene. Construct with [`Scene::new`], which checks every invariant the rest of
/// hausr relies on, so holders of a `Scene` never re-check.
#[derive(Debug, Clone)]
pub struct Scene {
    name: String,
    poses: Vec<Pose>,
    next: Vec<[Option<u32>; 4]>,
    /// Each state's best view. Shared, so that a house of rooms ([`Scene::side_by_side`])
    /// holds each view once.
    views: Vec<Arc<RgbImage>>,
    /// Each state's other views (a capture's other frames of it), best first; most are empty.
    more_views: Vec<Vec<Arc<RgbImage>>>,
    /// `more_offsets[s]..more_offsets[s + 1]` numbers state `s`'s other views among all
    /// states' other views.
    more_offsets: Vec<u32>,
    /// Each view's fit, best view first, when the scene records them (empty otherwise).
    fits: Vec<Vec<ViewFit>>,
    distances: Distances,
    grid_size: f32,
    camera: Option<SceneCamera>,
    /// How the scene was built from a capture (`capture::CaptureReport` as JSON), when it was.
    capture: Option<Arc<serde_json::Value>>,
}

impl Scene {
    /// Builds a scene, validating it: at least one state, one pose, one transition row and one
    /// view per state, successor indices in range, known headings, no duplicate poses, all views
    /// the same non-zero size. `source` names the file in error messages.
    pub fn new(
        source: &str,
        name: impl Into<String>,
        poses: Vec<Pose>,
        next: Vec<[Option<u32>; 4]>,
        views: Vec<RgbImage>,
    ) -> Result<Scene, SceneError> {
        Scene::on_grid(source, name, poses, next, views, GRID_SIZE)
    }

    /// [`Scene::new`] on a grid of `grid` metres (within [`GRID_SIZE_RANGE`]); poses are
    /// duplicates when they share a cell and heading on that grid.
    pub fn on_grid(
        source: &str,
        name: impl Into<String>,
        poses: Vec<Pose>,
        next: Vec<[Option<u32>; 4]>,
        views: Vec<RgbImage>,
        grid: f32,
    ) -> Result<Scene, SceneError> {
        if !(grid.is_finite() && GRID_SIZE_RANGE.contains(&f64::from(grid))) {
            return Err(SceneError::invalid(
                source,
                "grid_size",
                None,
                format!(
                    "{grid} m; a grid must be {} to {} m",
                    GRID_SIZE_RANGE.start(),
                    GRID_SIZE_RANGE.end()
                ),
            ));
        }
        let invalid = |field: &str, state: Option<usize>, reason: String| SceneError::Invalid {
            file: source.to_string(),
            field: field.to_string(),
            state,
            reason,
        };
        let count = poses.len();
        if count == 0 {
            return Err(invalid("states", None, "the scene has no states".into()));
        }
        if count >= usize::from(UNREACHABLE) {
            return Err(invalid(
                "states",
                None,
                format!("{count} states; at most {} are supported", UNREACHABLE - 1),
            ));
        }
        if next.len() != count {
            return Err(invalid(
                "graph",
                None,
                format!("{} transition rows for {count} states", next.len()),
            ));
        }
        if views.len() != count {
            return Err(invalid(
                "views",
                None,
                format!("{} views for {count} states", views.len()),
            ));
        }
        let mut seen = std::collections::HashMap::with_capacity(count);
        for (state, pose) in poses.iter().enumerate() {
            if !HEADINGS.contains(&pose.heading) {
                return Err(invalid(
                    "rotation",
                    Some(state),
                    format!("heading {} is not one of 0, 90, 180, 270", pose.heading),
                ));
            }
            if !pose.x.is_finite() || !pose.z.is_finite() {
                return Err(invalid(
                    "location",
                    Some(state),
                    format!("position ({}, {}) is not finite", pose.x, pose.z),
                ));
            }
            if let Some(first) = seen.insert(pose.key(grid), state) {
                return Err(invalid(
                    "location",
                    Some(state),
                    format!(
                        "duplicate of state {first}: both at x={} z={} heading {}",
                        pose.x, pose.z, pose.heading
                    ),
                ));
            }
        }
        for (state, row) in next.iter().enumerate() {
            for (action, successor) in row.iter().enumerate() {
                if let Some(successor) = successor {
                    if *successor as usize >= count {
                        return Err(invalid(
                            "graph",
                            Some(state),
                            format!(
                                "action {} leads to state {successor}, out of range 0..{count}",
                                Action::ALL[action].name()
                            ),
                        ));
                    }
                }
            }
        }
        let (width, height) = views[0].dimensions();
        if width == 0 || height == 0 {
            return Err(invalid("views", Some(0), "the view is empty".into()));
        }
        for (state, view) in views.iter().enumerate() {
            if view.dimensions() != (width, height) {
                return Err(invalid(
                    "views",
                    Some(state),
                    format!(
                        "view is {}x{}, but state 0's is {width}x{height}; all views must be the same size",
                        view.width(),
                        view.height()
                    ),
                ));
            }
        }
        let distances = Distances::compute(&next);
        Ok(Scene {
            name: name.into(),
            poses,
            next,
            views: views.into_iter().map(Arc::new).collect(),
            more_views: vec![Vec::new(); count],
            more_offsets: vec![0; count + 1],
            fits: Vec::new(),
            distances,
            grid_size: grid,
            camera: None,
            capture: None,
        })
    }

    /// The same scene, recording the camera its views were taken with.
    pub fn with_camera(mut self, source: &str, camera: SceneCamera) -> Result<Scene, SceneError> {
        camera
            .check()
            .map_err(|reason| SceneError::invalid(source, "camera", None, reason))?;
        self.camera = Some(camera);
        Ok(self)
    }

    /// The same scene with more views of its states (`more[s]`: state `s`'s other views, best
    /// first, each the scene's view size) and, when known, every view's fit (`fits[s]`: the
    /// best view's, then the others').
    pub fn with_more_views(
        mut self,
        source: &str,
        more: Vec<Vec<RgbImage>>,
        fits: Option<Vec<Vec<ViewFit>>>,
    ) -> Result<Scene, SceneError> {
        let invalid = |field: &str, state: Option<usize>, reason: String| {
            SceneError::invalid(source, field, state, reason)
        };
        let count = self.len();
        if more.len() != count {
            return Err(invalid(
                "views",
                None,
                format!(
                    "other views for {} states, but the scene has {count}",
                    more.len()
                ),
            ));
        }
        let size = self.view_size();
        for (state, views) in more.iter().enumerate() {
            if let Some(view) = views.iter().find(|v| v.dimensions() != size) {
                return Err(invalid(
                    "views",
                    Some(state),
                    format!(
                        "another view is {}x{}, but the scene's views are {}x{}",
                        view.width(),
                        view.height(),
                        size.0,
                        size.1
                    ),
                ));
            }
        }
        if let Some(fits) = &fits {
            if fits.len() != count {
                return Err(invalid(
                    "fits",
                    None,
                    format!("fits for {} states, but the scene has {count}", fits.len()),
                ));
            }
            for (state, (fit, views)) in fits.iter().zip(&more).enumerate() {
                if fit.len() != 1 + views.len() {
                    return Err(invalid(
                        "fits",
                        Some(state),
                        format!("{} fits for {} views", fit.len(), 1 + views.len()),
                    ));
                }
                if let Some(reason) = fit.iter().find_map(|f| f.check().err()) {
                    return Err(invalid("fits", Some(state), reason));
                }
            }
        }
        self.more_offsets = offsets(more.iter().map(Vec::len));
        self.more_views = more
            .into_iter()
            .map(|views| views.into_iter().map(Arc::new).collect())
            .collect();
        self.fits = fits.unwrap_or_default();
        Ok(self)
    }

    /// The same scene, recording how it was built from a capture.
    pub fn with_capture_report(mut self, report: serde_json::Value) -> Scene {
        self.capture = Some(Arc::new(report));
        self
    }

    /// Metres between neighbouring cells.
    pub fn grid_size(&self) -> f32 {
        self.grid_size
    }

    /// The camera the views were taken with, when the scene records it.
    pub fn camera(&self) -> Option<SceneCamera> {
        self.camera
    }

    /// How the scene was built from a capture, when it was (`capture::CaptureReport`).
    pub fn capture_report(&self) -> Option<&serde_json::Value> {
        self.capture.as_deref()
    }

    /// Several rooms as one scene with no passage between them: room k's state s is state
    /// `offset_k + s`, where `offset_k` is the state count of the rooms before it. Training over
    /// many rooms runs on this, so every index into frames, goals and distances stays one
    /// number; no episode can leave its room, since no state of one reaches another. Views are
    /// shared with the rooms, not copied, and may differ in size between rooms; poses repeat
    /// across rooms (a state's identity is its room and pose).
    pub fn side_by_side(name: impl Into<String>, rooms: &[&Scene]) -> Scene {
        let total: usize = rooms.iter().map(|room| room.len()).sum();
        let mut poses = Vec::with_capacity(total);
        let mut next = Vec::with_capacity(total);
        let mut views = Vec::with_capacity(total);
        let mut more_views = Vec::with_capacity(total);
        let mut fits = Vec::with_capacity(total);
        let every_fit = rooms.iter().all(|room| !room.fits.is_empty());
        for room in rooms {
            let offset = poses.len() as u32;
            poses.extend_from_slice(&room.poses);
            next.extend(
                room.next
                    .iter()
                    .map(|row| row.map(|successor| successor.map(|s| s + offset))),
            );
            views.extend(room.views.iter().cloned());
            more_views.extend(room.more_views.iter().cloned());
            if every_fit {
                fits.extend(room.fits.iter().cloned());
            }
        }
        let distances = Distances::compute(&next);
        Scene {
            name: name.into(),
            poses,
            next,
            views,
            more_offsets: offsets(more_views.iter().map(Vec::len)),
            more_views,
            fits,
            distances,
            grid_size: rooms.first().map_or(GRID_SIZE, |room| room.grid_size),
            camera: None,
            capture: None,
        }
    }

    /// Reads a scene from a file in any supported format, told apart by content: HDF5
    /// (Zhu et al. dumps), zip or gzip-compressed tar (native archives).
    pub fn load(path: &Path) -> Result<Scene, SceneError> {
        let source = path.display().to_string();
        let metadata = std::fs::metadata(path).map_err(|e| SceneError::io(&source, e))?;
        if metadata.len() > archive::Limits::default().max_input_bytes {
            return Err(SceneError::TooLarge {
                file: source,
                what: "input file".into(),
                limit: archive::Limits::default().max_input_bytes,
            });
        }
        let mut magic = [0u8; 8];
        {
            use std::io::Read;
            let mut file = std::fs::File::open(path).map_err(|e| SceneError::io(&source, e))?;
            let read = file
                .read(&mut magic)
                .map_err(|e| SceneError::io(&source, e))?;
            if read < 4 {
                return Err(SceneError::UnknownFormat { file: source });
            }
        }
        match SceneFormat::sniff(&magic) {
            Some(SceneFormat::Hdf5) => hdf5::read(path),
            Some(SceneFormat::Zip) | Some(SceneFormat::TarGz) => {
                let bytes = std::fs::read(path).map_err(|e| SceneError::io(&source, e))?;
                archive::read_bytes(&source, &bytes, &archive::Limits::default())
            }
            None => Err(SceneError::UnknownFormat { file: source }),
        }
    }

    /// Reads a scene from bytes held in memory (an upload), told apart by content.
    pub fn from_bytes(
        source: &str,
        bytes: &[u8],
        limits: &archive::Limits,
    ) -> Result<Scene, SceneError> {
        if bytes.len() as u64 > limits.max_input_bytes {
            return Err(SceneError::TooLarge {
                file: source.into(),
                what: "input".into(),
                limit: limits.max_input_bytes,
            });
        }
        match SceneFormat::sniff(bytes) {
            Some(SceneFormat::Hdf5) => {
                // The HDF5 library reads files, not buffers: spill to a private temporary file.
                let mut file =
                    tempfile::NamedTempFile::new().map_err(|e| SceneError::io(source, e))?;
                std::io::Write::write_all(&mut file, bytes)
                    .map_err(|e| SceneError::io(source, e))?;
                hdf5::read_named(file.path(), source)
            }
            Some(SceneFormat::Zip) | Some(SceneFormat::TarGz) => {
                archive::read_bytes(source, bytes, limits)
            }
            None => Err(SceneError::UnknownFormat {
                file: source.into(),
            }),
        }
    }

    /// Writes the scene as a native archive (`.zip`, or `.tar.gz` when the path ends so) or,
    /// for `.h5`/`.hdf5`, in the Zhu et al. HDF5 layout, atomically: a temporary file beside
    /// the target, renamed into place.
    pub fn save(&self, path: &Path) -> Result<(), SceneError> {
        let extension = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        if extension.eq_ignore_ascii_case("h5") || extension.eq_ignore_ascii_case("hdf5") {
            hdf5::write(self, path)
        } else {
            archive::write(self, path)
        }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    pub fn pose(&self, state: usize) -> Pose {
        self.poses[state]
    }

    /// The successor table as stored: `None` where the move is blocked.
    pub fn transitions(&self) -> &[[Option<u32>; 4]] {
        &self.next
    }

    /// Where `action` takes the agent from `state` (a blocked move leaves it where it is).
    #[inline]
    pub fn step(&self, state: usize, action: Action) -> usize {
        match self.next[state][action.index()] {
            Some(successor) => successor as usize,
            None => state,
        }
    }

    pub fn views(&self) -> impl ExactSizeIterator<Item = &RgbImage> {
        self.views.iter().map(|view| &**view)
    }

    pub fn view(&self, state: usize) -> &RgbImage {
        &self.views[state]
    }

    /// How many views state `state` has: its best and its others.
    pub fn view_count(&self, state: usize) -> usize {
        1 + self.more_views[state].len()
    }

    /// Views of all states together.
    pub fn total_views(&self) -> usize {
        self.len() + self.more_views.iter().map(Vec::len).sum::<usize>()
    }

    /// Whether some state has more than one view.
    pub fn has_more_views(&self) -> bool {
        self.total_views() > self.len()
    }

    /// State `state`'s views, its best first.
    pub fn state_views(&self, state: usize) -> impl Iterator<Item = &RgbImage> {
        std::iter::once(&*self.views[state]).chain(self.more_views[state].iter().map(|v| &**v))
    }

    /// Every view's fit (`[state][view]`, best view first), when the scene records them.
    pub fn view_fits(&self, state: usize) -> Option<&[ViewFit]> {
        self.fits.get(state).map(Vec::as_slice)
    }

    /// The number of view `view` of state `state` among all the scene's views: the best views
    /// are `0..len()` in state order (a state's best view has the state's number), the others
    /// follow, state by state.
    #[inline]
    pub fn view_index(&self, state: usize, view: usize) -> usize {
        if view == 0 {
            state
        } else {
            self.len() + self.more_offsets[state] as usize + view - 1
        }
    }

    /// Every view in [`Scene::view_index`] order, with the state it shows.
    pub fn all_views(&self) -> impl Iterator<Item = (usize, &RgbImage)> {
        let best = self.views.iter().enumerate().map(|(s, v)| (s, &**v));
        let more = (self.more_views.iter().enumerate())
            .flat_map(|(s, views)| views.iter().map(move |v| (s, &**v)));
        best.chain(more)
    }

    /// (width, height) of every view.
    pub fn view_size(&self) -> (u32, u32) {
        self.views[0].dimensions()
    }

    pub fn distances(&self) -> &Distances {
        &self.distances
    }

    /// Shortest path length in steps, `None` when unreachable.
    pub fn distance(&self, from: usize, to: usize) -> Option<u32> {
        self.distances.get(from, to)
    }

    /// States from which `goal` can be reached, excluding the goal itself: where episodes start.
    pub fn start_states(&self, goal: usize) -> Vec<usize> {
        (0..self.len())
            .filter(|&s| s != goal && self.distance(s, goal).is_some())
            .collect()
    }

    /// Number of (state, action) pairs whose move is blocked.
    pub fn blocked_moves(&self) -> usize {
        self.next.iter().flatten().filter(|s| s.is_none()).count()
    }
}

/// Running sums of `counts`, starting at 0: `counts.len() + 1` entries.
fn offsets(counts: impl Iterator<Item = usize>) -> Vec<u32> {
    std::iter::once(0)
        .chain(counts.scan(0u32, |sum, n| {
            *sum += n as u32;
            Some(*sum)
        }))
        .collect()
}

/// File formats a scene can come in, recognised by their first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SceneFormat {
    Hdf5,
    Zip,
    TarGz,
}

impl SceneFormat {
    pub fn sniff(bytes: &[u8]) -> Option<SceneFormat> {
        if bytes.starts_with(b"\x89HDF\r\n\x1a\n") {
            Some(SceneFormat::Hdf5)
        } else if bytes.starts_with(b"PK\x03\x04") || bytes.starts_with(b"PK\x05\x06") {
            Some(SceneFormat::Zip)
        } else if bytes.starts_with(&[0x1f, 0x8b]) {
            Some(SceneFormat::TarGz)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bfs_distances_on_a_hand_made_graph() {
        // 0 -> 1 -> 2 -> 0 (cycle by forward), 3 reaches 0 but nothing reaches 3.
        let next = vec![
            [Some(1), None, None, None],
            [Some(2), None, None, None],
            [Some(0), None, None, None],
            [Some(0), None, None, None],
        ];
        let d = Distances::compute(&next);
        assert_eq!(d.get(0, 2), Some(2));
        assert_eq!(d.get(2, 1), Some(2));
        assert_eq!(d.get(3, 2), Some(3));
        assert_eq!(d.get(0, 3), None);
        assert_eq!(d.get(1, 1), Some(0));
        assert_eq!(d.unreachable_pairs(), 3);
    }

    #[test]
    fn actions_round_trip_by_name_and_index() {
        for action in Action::ALL {
            assert_eq!(Action::from_name(action.name()), Some(action));
            assert_eq!(Action::from_index(action.index()), Some(action));
        }
        assert_eq!(Action::from_index(4), None);
    }
}
