//! `hausr bench train`'s measurement: frames/s, the compute bound, each phase's time and, on
//! several cores, the ceiling of as many one-core jobs run at once.

mod common;

use hausr::bench::train_speed;

#[test]
fn two_cores_are_measured_beside_their_bound_and_the_exchange_free_ceiling() {
    let scene = common::tiny_scene();
    let mut config = common::tiny_training(0);
    for cores in [1, 2] {
        config.run.threads = Some(cores);
        let speed = train_speed::measure(&scene, &[3, 10], &config, 3).unwrap();
        assert_eq!(speed.cores, cores);
        assert!(speed.training_frames_per_second > 0.0);
        assert!(speed.bound_samples_per_second > 0.0);
        assert!(speed.goals_per_update >= 1);
        let phase = |key: &str| {
            speed
                .phases
                .iter()
                .find(|(k, _)| k == key)
                .map(|(_, ms)| *ms)
                .unwrap()
        };
        assert!(phase("ms_backward") > 0.0, "{:?}", speed.phases);
        if cores == 1 {
            assert_eq!(speed.ceiling_frames_per_second, None);
            // Alone, a learner exchanges nothing: the phase is only its timer's laps.
            assert!(phase("ms_exchange") < 1.0, "{:?}", speed.phases);
        } else {
            assert!(speed.ceiling_frames_per_second.unwrap() > 0.0);
            assert!(phase("ms_exchange") > 0.0, "{:?}", speed.phases);
        }
    }
}
