//! The planner's belief over a map's states: Bayes' rule with the frame's likelihood, and the
//! transition table for moves. The maths are plain functions of plain vectors, checked by hand
//! in the tests below.

use super::Map;
use crate::scene::Action;

/// A probability for every state of a map; it sums to one.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    probabilities: Vec<f32>,
}

/// What a frame told the belief.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seen {
    pub nearest_distance: f32,
    pub far: bool,
}

impl Belief {
    pub fn uniform(states: usize) -> Belief {
        Belief {
            probabilities: vec![1.0 / states.max(1) as f32; states],
        }
    }

    pub fn probabilities(&self) -> &[f32] {
        &self.probabilities
    }

    pub fn of(&self, state: usize) -> f32 {
        self.probabilities[state]
    }

    /// The most likely state and its probability (the lowest number among ties).
    pub fn most_likely(&self) -> (usize, f32) {
        self.probabilities
            .iter()
            .copied()
            .enumerate()
            .fold(
                (0, f32::MIN),
                |best, (s, p)| if p > best.1 { (s, p) } else { best },
            )
    }

    /// Bayes' rule with a frame (version-2 preprocessed at the map's resolution): each state's
    /// likelihood falls by `e` for every [`crate::domain::PlannerConfig::planner_temperature`]
    /// grey levels its nearest view is farther than the nearest state's. A frame far from
    /// every state (another room, a covered lens) leaves the belief as it was.
    pub fn observe(&mut self, map: &Map, frame: &[u8]) -> Seen {
        let distances = map.views().state_distances(frame);
        let settings = map.settings();
        let nearest = distances.iter().copied().fold(f32::INFINITY, f32::min);
        // A frame with no picture in it (a covered lens, darkness) normalises to flat grey,
        // which is near nothing in particular: it is no evidence either.
        let far = f64::from(nearest) > settings.planner_far_distance
            || standard_deviation(frame) < FLAT_SD;
        if !far {
            let temperature = settings.planner_temperature as f32;
            self.weigh(&likelihoods(&distances, temperature));
            self.spread(settings.planner_floor as f32);
        }
        Seen {
            nearest_distance: nearest,
            far,
        }
    }

    /// After `action`: each state's probability moves to where the action leads, but for the
    /// chance [`crate::domain::PlannerConfig::planner_slip`] that the robot stayed.
    pub fn predict(&mut self, map: &Map, action: Action) {
        let slip = map.settings().planner_slip as f32;
        self.probabilities = moved(&self.probabilities, slip, |s| map.next(s, action));
    }

    /// After a move nobody knows: any of the four actions, or none, each as likely.
    pub fn predict_unknown(&mut self, map: &Map) {
        let mut next = vec![0.0; self.probabilities.len()];
        let share = 1.0 / (Action::COUNT + 1) as f32;
        for (s, &p) in self.probabilities.iter().enumerate() {
            next[s] += p * share;
            for action in Action::ALL {
                next[map.next(s, action)] += p * share;
            }
        }
        self.probabilities = next;
    }

    /// Multiplies by `likelihoods` and renormalises (a belief they all but rule out keeps
    /// its shape rather than dividing by nothing).
    pub fn weigh(&mut self, likelihoods: &[f32]) {
        let total: f32 = self
            .probabilities
            .iter()
            .zip(likelihoods)
            .map(|(p, l)| p * l)
            .sum();
        if total > f32::MIN_POSITIVE {
            for (p, l) in self.probabilities.iter_mut().zip(likelihoods) {
                *p = *p * l / total;
            }
        }
    }

    /// Spreads the share `floor` of the belief evenly over every state.
    pub fn spread(&mut self, floor: f32) {
        let even = floor / self.probabilities.len().max(1) as f32;
        for p in &mut self.probabilities {
            *p = (1.0 - floor) * *p + even;
        }
    }

    /// The states holding the most belief, most likely first, until they hold `mass` of it
    /// or number `most`.
    pub fn likely(&self, mass: f32, most: usize) -> Vec<(usize, f32)> {
        let mut order: Vec<(usize, f32)> = self.probabilities.iter().copied().enumerate().collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let mut held = 0.0;
        let mut kept = Vec::new();
        for (s, p) in order {
            if held >= mass || kept.len() >= most {
                break;
            }
            held += p;
            kept.push((s, p));
        }
        kept
    }
}

/// Below this standard deviation (grey levels) a frame holds no picture.
pub const FLAT_SD: f64 = 2.0;

/// The standard deviation of a frame's grey levels.
pub fn standard_deviation(frame: &[u8]) -> f64 {
    let n = frame.len().max(1) as f64;
    let mean = frame.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    (frame
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / n)
        .sqrt()
}

/// `exp(-(d - nearest) / temperature)` per state.
pub fn likelihoods(distances: &[f32], temperature: f32) -> Vec<f32> {
    let nearest = distances.iter().copied().fold(f32::INFINITY, f32::min);
    distances
        .iter()
        .map(|&d| (-(d - nearest) / temperature).exp())
        .collect()
}

/// A belief after a move whose outcome from `s` is `next(s)`, with the chance `slip` of
/// staying.
pub fn moved(probabilities: &[f32], slip: f32, next: impl Fn(usize) -> usize) -> Vec<f32> {
    let mut out = vec![0.0; probabilities.len()];
    for (s, &p) in probabilities.iter().enumerate() {
        out[next(s)] += (1.0 - slip) * p;
        out[s] += slip * p;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f32], b: &[f32]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)
    }

    #[test]
    fn likelihoods_fall_by_e_per_temperature() {
        let l = likelihoods(&[10.0, 13.0, 16.0], 3.0);
        assert!(close(&l, &[1.0, (-1.0f32).exp(), (-2.0f32).exp()]), "{l:?}");
    }

    #[test]
    fn bayes_rule_by_hand() {
        let mut b = Belief {
            probabilities: vec![0.5, 0.25, 0.25],
        };
        // Posterior ∝ prior × likelihood: 0.5·0.2, 0.25·0.4, 0.25·0.4 = 0.1, 0.1, 0.1.
        b.weigh(&[0.2, 0.4, 0.4]);
        assert!(close(b.probabilities(), &[1.0 / 3.0; 3]));
        // A floor of 0.3 over three states: 0.7 × 1/3 + 0.1 each, still a third.
        b.spread(0.3);
        assert!(close(b.probabilities(), &[1.0 / 3.0; 3]));
        let mut sharp = Belief {
            probabilities: vec![1.0, 0.0, 0.0],
        };
        sharp.spread(0.3);
        assert!(close(sharp.probabilities(), &[0.8, 0.1, 0.1]));
        // Likelihoods that rule everything out leave the belief as it was.
        sharp.weigh(&[0.0, 0.0, 0.0]);
        assert!(close(sharp.probabilities(), &[0.8, 0.1, 0.1]));
    }

    #[test]
    fn a_move_carries_the_belief_along_the_table_with_its_slip() {
        // A corridor 0 → 1 → 2 (2 is a wall's end: it stays).
        let next = |s: usize| (s + 1).min(2);
        let out = moved(&[0.6, 0.4, 0.0], 0.1, next);
        // 0: 0.1·0.6 stays; 1: 0.9·0.6 arrives + 0.1·0.4 stays; 2: 0.9·0.4.
        assert!(close(&out, &[0.06, 0.58, 0.36]), "{out:?}");
        assert!((out.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn the_likely_states_stop_at_the_mass_asked() {
        let b = Belief {
            probabilities: vec![0.1, 0.6, 0.05, 0.25],
        };
        assert_eq!(b.most_likely(), (1, 0.6));
        let kept: Vec<usize> = b.likely(0.8, 10).into_iter().map(|(s, _)| s).collect();
        assert_eq!(kept, vec![1, 3]);
        assert_eq!(b.likely(1.0, 2).len(), 2);
    }
}
