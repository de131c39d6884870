//! Which state an image shows: the one rule of goal matching, for goal photos
//! (`POST /scenes/{id}/goals`) and `hausr bench capture`'s goals alike.
//!
//! The image and every view are preprocessed as in training at the match resolution, then
//! each is brought to one brightness and contrast ([`normalise`]): a photo taken at another
//! exposure, or a captured view the phone exposed differently, is compared by what it shows.
//! The answer is the nearest state by mean absolute difference, with the runner-up (the
//! nearest other state): a runner-up within [`MIN_MARGIN`] of the best cannot be told apart
//! from it, and a goal is never guessed between two places.
//!
//! A goal may be photographed as a turn: up to [`MAX_TURN_PHOTOS`] photos, each taken after a
//! right turn in place. A state's distance is then the mean of each photo's distance to the
//! state that many right turns on, so the headings around the goal tell apart places whose
//! one view looks alike.

use image::RgbImage;

use super::preprocess::normalise;
use super::preprocess::{preprocess_view, SceneFrames};
use crate::scene::{Action, Scene};

/// Least gap, in grey levels of the normalised frames, between the best state's distance and
/// the runner-up's for the match to name one place.
pub const MIN_MARGIN: f32 = 1.5;

/// The most photos a goal's turn may have: four right turns come back to the first heading.
pub const MAX_TURN_PHOTOS: usize = 4;

/// A state and how far the image is from its view: mean absolute difference of the
/// normalised frames, 0..=255.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nearest {
    pub state: usize,
    pub distance: f32,
}

/// What an image matched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalMatch {
    pub best: Nearest,
    /// The nearest other state (none in a scene of one state).
    pub runner_up: Option<Nearest>,
}

impl GoalMatch {
    /// Whether the runner-up is too near the best to tell the two apart.
    pub fn ambiguous(&self) -> bool {
        self.runner_up
            .is_some_and(|r| r.distance - self.best.distance < MIN_MARGIN)
    }

    /// Why the rule names no place for this match, if it does not: the best state is farther
    /// than `max_distance`, or the runner-up is too near it.
    pub fn refusal(&self, max_distance: f32) -> Option<Refusal> {
        if self.best.distance > max_distance {
            Some(Refusal::TooFar)
        } else if self.ambiguous() {
            Some(Refusal::Ambiguous)
        } else {
            None
        }
    }
}

/// Why an image names no state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// No view is near enough.
    TooFar,
    /// Two states are about as near.
    Ambiguous,
}

/// How much farther a photograph may be from a scene built from a capture than from a
/// rendered one: a captured view is a photograph too, and a new photograph of the same spot
/// differs from it by exposure and a few centimetres of position.
pub const CAPTURED_MATCH_FACTOR: f32 = 2.0;

/// The largest distance at which an image still matches a view of `scene`, for a server
/// whose limit for rendered scenes is `max_distance`.
pub fn max_distance_in(scene: &Scene, max_distance: f32) -> f32 {
    match scene.capture_report() {
        Some(_) => CAPTURED_MATCH_FACTOR * max_distance,
        None => max_distance,
    }
}

/// A scene's views as goal matching compares them, computed once.
#[derive(Debug, Clone)]
pub struct GoalViews {
    frames: SceneFrames,
    /// Each state's right turn, if the scene has its heading.
    right_turns: Vec<Option<usize>>,
}

impl GoalViews {
    pub fn new(scene: &Scene, resolution: u32) -> GoalViews {
        GoalViews {
            frames: SceneFrames::new(scene, resolution).map_frames(normalise),
            right_turns: scene
                .transitions()
                .iter()
                .map(|next| next[Action::TurnRight.index()].map(|s| s as usize))
                .collect(),
        }
    }

    pub fn resolution(&self) -> u32 {
        self.frames.resolution()
    }

    /// The states nearest an image, each at the distance of its nearest view.
    pub fn match_image(&self, image: &RgbImage) -> GoalMatch {
        self.match_frame(&preprocess_view(image, self.resolution()))
    }

    /// The states nearest a frame already preprocessed at [`GoalViews::resolution`] (not yet
    /// normalised).
    pub fn match_frame(&self, frame: &[u8]) -> GoalMatch {
        nearest_two(&self.state_distances(frame))
    }

    /// The states nearest a turn of images: the first shows the goal, each next one the view
    /// after a right turn in place ([`MAX_TURN_PHOTOS`] at most). One image is
    /// [`GoalViews::match_image`].
    pub fn match_turn(&self, images: &[RgbImage]) -> GoalMatch {
        let frames: Vec<Vec<u8>> = images
            .iter()
            .map(|image| preprocess_view(image, self.resolution()))
            .collect();
        nearest_two(&self.turn_distances(&frames))
    }

    /// Each state's distance from a turn of frames: the mean, over the frames, of each
    /// frame's distance to the state that many right turns on. A turn the scene lacks (a
    /// heading the capture did not keep) leaves that frame and the ones after it out of the
    /// state's mean.
    pub fn turn_distances(&self, frames: &[Vec<u8>]) -> Vec<f32> {
        assert!(
            (1..=MAX_TURN_PHOTOS).contains(&frames.len()),
            "a turn of 1 to {MAX_TURN_PHOTOS} frames"
        );
        let per_frame: Vec<Vec<f32>> = frames.iter().map(|f| self.state_distances(f)).collect();
        (0..self.states())
            .map(|state| {
                let (mut sum, mut count, mut at) = (0.0, 0u16, Some(state));
                for distances in &per_frame {
                    let Some(here) = at else { break };
                    sum += distances[here];
                    count += 1;
                    at = self.right_turns[here].filter(|&next| next != here);
                }
                sum / f32::from(count)
            })
            .collect()
    }
}

/// The best state of per-state distances, and the runner-up.
fn nearest_two(nearest: &[f32]) -> GoalMatch {
    let mut best: Option<Nearest> = None;
    let mut runner_up: Option<Nearest> = None;
    for (state, &distance) in nearest.iter().enumerate() {
        let here = Nearest { state, distance };
        if best.is_none_or(|b| here.distance < b.distance) {
            runner_up = best;
            best = Some(here);
        } else if runner_up.is_none_or(|r| here.distance < r.distance) {
            runner_up = Some(here);
        }
    }
    GoalMatch {
        best: best.expect("a scene has at least one state"),
        runner_up,
    }
}

impl GoalViews {
    /// States (by number): frames `0..states()` of [`GoalViews::frames`] are their best views.
    pub fn states(&self) -> usize {
        self.frames.state_count()
    }

    /// The normalised views, numbered as [`Scene::view_index`] numbers them.
    pub fn frames(&self) -> &SceneFrames {
        &self.frames
    }

    /// Each state's distance from a frame preprocessed at [`GoalViews::resolution`] (not yet
    /// normalised): the mean absolute difference of the normalised frame and the state's
    /// nearest view.
    pub fn state_distances(&self, frame: &[u8]) -> Vec<f32> {
        assert_eq!(
            frame.len(),
            self.frames.frame_len(),
            "frame at the wrong resolution"
        );
        let frame = normalise(frame);
        let mut nearest = vec![f32::INFINITY; self.frames.state_count()];
        for index in 0..self.frames.len() {
            let distance = mean_abs_diff(self.frames.frame(index), &frame);
            let state = &mut nearest[self.frames.state_of(index)];
            *state = state.min(distance);
        }
        nearest
    }
}

/// The mean absolute difference of two frames of one length, 0..=255.
pub fn mean_abs_diff(a: &[u8], b: &[u8]) -> f32 {
    super::arrival::sum_abs_diff(a, b) as f32 / a.len().max(1) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::preprocess::NORMALISED_MEAN;

    #[test]
    fn normalising_takes_out_exposure_and_keeps_the_picture() {
        let frame: Vec<u8> = (0..100u32).map(|i| (60 + (i * 7) % 80) as u8).collect();
        let darker: Vec<u8> = frame.iter().map(|&v| (f64::from(v) * 0.7) as u8).collect();
        let (a, b) = (normalise(&frame), normalise(&darker));
        let mean = a.iter().map(|&v| f64::from(v)).sum::<f64>() / 100.0;
        assert!((mean - NORMALISED_MEAN).abs() < 1.0, "{mean}");
        let difference: u32 = a
            .iter()
            .zip(&b)
            .map(|(x, y)| u32::from(x.abs_diff(*y)))
            .sum();
        assert!(difference <= 100 * 2, "{difference}");
        // A flat frame stays flat, at the mean.
        assert!(normalise(&[90; 16]).iter().all(|&v| v == 128));
    }

    /// The tiny layout at 48 × 36, and its views as goal matching compares them at 24 px.
    fn tiny() -> (Scene, GoalViews) {
        let scene = crate::scene::render::generate(
            "tiny",
            &crate::scene::render::RenderOptions {
                width: 48,
                height: 36,
                ..Default::default()
            },
        )
        .unwrap();
        let views = GoalViews::new(&scene, 24);
        (scene, views)
    }

    #[test]
    fn a_view_matches_its_own_state_with_the_runner_up_beside_it() {
        let (scene, views) = tiny();
        for state in [0, 7, 21] {
            let m = views.match_image(scene.view(state));
            assert_eq!(
                m.best,
                Nearest {
                    state,
                    distance: 0.0
                }
            );
            let runner_up = m.runner_up.unwrap();
            assert_ne!(runner_up.state, state);
            assert!(runner_up.distance > MIN_MARGIN, "{m:?}");
            assert!(!m.ambiguous());
            // The same view at another exposure matches the same state.
            let darker = image::RgbImage::from_fn(48, 36, |x, y| {
                image::Rgb(
                    scene
                        .view(state)
                        .get_pixel(x, y)
                        .0
                        .map(|v| (f32::from(v) * 0.6) as u8),
                )
            });
            assert_eq!(views.match_image(&darker).best.state, state);
        }
    }

    /// Two states whose one view is alike are told apart by the views a right turn on, and a
    /// turn of one photo is the one-photo match.
    #[test]
    fn a_turn_of_photos_tells_apart_states_whose_one_view_is_alike() {
        let (scene, views) = tiny();
        let turn_of = |state: usize, photos: usize| -> Vec<image::RgbImage> {
            std::iter::successors(Some(state), |&s| Some(scene.step(s, Action::TurnRight)))
                .take(photos)
                .map(|s| scene.view(s).clone())
                .collect()
        };
        for state in [0, 7, 21] {
            assert_eq!(
                views.match_turn(&turn_of(state, 1)),
                views.match_image(scene.view(state))
            );
            let four = views.match_turn(&turn_of(state, 4));
            assert_eq!(four.best.state, state);
            assert_eq!(four.best.distance, 0.0);
        }
        // State 1's first photo shown as state 0's: one photo names state 0, and the turn's
        // other three name state 1.
        let mut mixed = turn_of(1, 4);
        mixed[0] = scene.view(0).clone();
        let matched = views.match_turn(&mixed);
        assert_eq!(matched.best.state, 1, "{matched:?}");
        let one = views.match_frame(&preprocess_view(&mixed[0], 24));
        assert_eq!(one.best.state, 0);
    }

    #[test]
    fn two_states_with_one_view_are_ambiguous() {
        let m = GoalMatch {
            best: Nearest {
                state: 3,
                distance: 4.0,
            },
            runner_up: Some(Nearest {
                state: 9,
                distance: 5.0,
            }),
        };
        assert!(m.ambiguous());
        let clear = GoalMatch {
            runner_up: Some(Nearest {
                state: 9,
                distance: 9.0,
            }),
            ..m
        };
        assert!(!clear.ambiguous());
        assert_eq!(m.refusal(10.0), Some(Refusal::Ambiguous));
        assert_eq!(clear.refusal(10.0), None);
        // Too far outranks ambiguous: neither state is the place.
        assert_eq!(m.refusal(3.0), Some(Refusal::TooFar));
        assert_eq!(clear.refusal(3.9), Some(Refusal::TooFar));
    }
}
