//! The planner's choice of move: along the shortest path over the belief (the expected steps
//! left, as QMDP reads a belief), or, while the belief is spread, the move whose outcomes best
//! tell the likely states apart (least expected entropy after the next frame).

use super::{Belief, Map};
use crate::scene::Action;

/// Belief mass, and most states, that the expected entropy is computed over.
const LIKELY_MASS: f32 = 0.99;
const LIKELY_MOST: usize = 24;

/// Expected entropies closer than this (nats) are a tie, broken by the steps left.
const ENTROPY_TIE: f32 = 0.05;

/// The next move towards `goal`, and whether it was chosen to tell states apart.
pub fn action(map: &Map, belief: &Belief, goal: usize) -> (Action, bool) {
    let steps = expected_steps(map, belief, goal);
    let (_, confidence) = belief.most_likely();
    if f64::from(confidence) >= map.settings().planner_confidence {
        return (Action::ALL[argmin(&steps)], false);
    }
    let entropy = Action::ALL.map(|a| expected_entropy(map, belief, a));
    let least = entropy.iter().copied().fold(f32::INFINITY, f32::min);
    let best = (0..Action::COUNT)
        .filter(|&a| entropy[a] <= least + ENTROPY_TIE)
        .min_by(|&a, &b| steps[a].total_cmp(&steps[b]))
        .expect("four actions");
    (Action::ALL[best], true)
}

/// Per action, the expected steps from where it leads to the goal (an unreachable goal counts
/// as many steps as the map has states).
pub fn expected_steps(map: &Map, belief: &Belief, goal: usize) -> [f32; 4] {
    let far = map.states() as f32;
    Action::ALL.map(|action| {
        belief
            .probabilities()
            .iter()
            .enumerate()
            .filter(|(_, &p)| p > 0.0)
            .map(|(s, &p)| {
                let to = map.next(s, action);
                p * map.distance(to, goal).map_or(far, |d| d as f32)
            })
            .sum()
    })
}

/// The entropy the belief is expected to have after `action` and the frame it brings: over
/// the likely states, each taken as the truth in turn, the posterior over where they lead
/// given that truth's view, weighed by how unlike the other outcomes' views are.
pub fn expected_entropy(map: &Map, belief: &Belief, action: Action) -> f32 {
    let mut outcomes: Vec<(usize, f32)> = Vec::new();
    for (s, p) in belief.likely(LIKELY_MASS, LIKELY_MOST) {
        let to = map.next(s, action);
        match outcomes.iter_mut().find(|(t, _)| *t == to) {
            Some((_, w)) => *w += p,
            None => outcomes.push((to, p)),
        }
    }
    let temperature = map.settings().planner_temperature as f32;
    let total: f32 = outcomes.iter().map(|o| o.1).sum();
    let alike = |a: usize, b: usize| (-map.between(a, b) / temperature).exp();
    outcomes
        .iter()
        .map(|&(truth, weight)| {
            let posterior: Vec<f32> = outcomes
                .iter()
                .map(|&(other, w)| w * alike(truth, other))
                .collect();
            weight / total * entropy(&posterior)
        })
        .sum()
}

/// The entropy (nats) of unnormalised weights.
pub fn entropy(weights: &[f32]) -> f32 {
    let total: f32 = weights.iter().sum();
    if total <= 0.0 {
        return 0.0;
    }
    weights
        .iter()
        .filter(|&&w| w > 0.0)
        .map(|&w| {
            let p = w / total;
            -p * p.ln()
        })
        .sum()
}

fn argmin(values: &[f32]) -> usize {
    (0..values.len())
        .min_by(|&a, &b| values[a].total_cmp(&values[b]))
        .expect("not empty")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entropy_by_hand() {
        assert_eq!(entropy(&[1.0]), 0.0);
        assert!((entropy(&[1.0, 1.0]) - std::f32::consts::LN_2).abs() < 1e-6);
        // Unnormalised weights are normalised first.
        assert!((entropy(&[3.0, 3.0, 3.0, 3.0]) - 4f32.ln()).abs() < 1e-6);
        assert_eq!(entropy(&[0.0, 0.0]), 0.0);
    }

    #[test]
    fn ties_go_to_the_first_action() {
        assert_eq!(argmin(&[2.0, 1.0, 1.0, 3.0]), 1);
    }
}
