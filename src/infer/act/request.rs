//! A `/act` request as the serving layer takes it: the shape of its fields already checked (the
//! route does that), nothing yet resolved against checkpoints, goals or frames.

use crate::scene::Action;
use crate::store::Id;

/// The views as sent.
pub enum Frames {
    /// Four base64 PNG/JPEG images, oldest first.
    Images(Vec<String>),
    /// One base64 block of `4×R×R` preprocessed bytes.
    Raw(String),
    /// One view standing for all four (the first-frame rule).
    OneImage(String),
    OneRaw(String),
}

/// The goal as sent.
pub enum GoalSpec {
    Id(Id),
    State(u32),
    Image(String),
}

/// A request that names its model, goal and window (and may start an episode).
pub struct Start {
    /// A checkpoint id or an alias; without it, the newest trained checkpoint of `scene`.
    pub checkpoint: Option<String>,
    /// The room the robot is in.
    pub scene: Option<Id>,
    pub frames: Frames,
    pub goal: GoalSpec,
    /// `"episode": "new"`: start an episode and answer its id.
    pub new_episode: bool,
    /// Refuse an image goal the goal-matching rule names no place for.
    pub strict_goal: bool,
    /// Sample the action from π instead of taking the most probable one.
    pub sample: bool,
}

/// A step of an episode: its newest view only.
pub struct Step {
    pub episode: Id,
    /// The newest view, a base64 PNG/JPEG (`frame`) or `R×R` raw bytes (`frame_raw`).
    pub frame: Option<String>,
    pub frame_raw: Option<String>,
    /// The action the robot took since the last answer, when it was not the one answered.
    pub taken: Option<Action>,
    pub sample: bool,
}
