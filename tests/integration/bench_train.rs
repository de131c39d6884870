//! `hausr bench train` as a user runs it, on the tiny scene with a tiny network: per core
//! count, training frames/s beside the compute bound, the goals each update embeds, each
//! phase's time and, on several cores, the ceiling of as many one-core jobs run at once.

use crate::common;

use std::time::Duration;

use crate::common::process::Spawn;

/// The number on the line of `section` that starts with `label`, before `unit`.
fn figure(section: &str, label: &str, unit: &str) -> f64 {
    let line = section
        .lines()
        .find(|l| l.starts_with(label))
        .unwrap_or_else(|| panic!("no '{label}' line in:\n{section}"));
    let before = line[label.len()..].split(unit).next().unwrap();
    before
        .trim()
        .parse()
        .unwrap_or_else(|e| panic!("'{line}': {e}"))
}

#[test]
fn two_cores_are_measured_beside_their_bound_and_the_exchange_free_ceiling() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("tiny.zip");
    std::fs::write(&scene, common::tiny_zip()).unwrap();
    let net = format!("net={}", common::tiny_net_json());
    let (status, output) = Spawn::new("hausr bench train", &["bench", "train"])
        .arg("--scene")
        .arg(&scene)
        .args(&["--goals", "3,10", "--resolution", "36", "--agents", "16"])
        .args(&[
            "--device",
            "cpu",
            "--updates",
            "3",
            "--cores",
            "1,2",
            "--set",
        ])
        .arg(net)
        .run_to_exit(Duration::from_secs(600));
    assert!(status.success(), "{output}");

    let sections: Vec<&str> = output.split("--- ").skip(1).collect();
    assert_eq!(sections.len(), 2, "{output}");
    for (section, cores) in sections.iter().zip([1, 2]) {
        assert!(
            section.starts_with(&format!("{cores} core(s), {cores} learner(s)")),
            "{section}"
        );
        let bound = figure(section, "actor-critic forward+backward", "samples/s");
        let training = figure(section, "hausr training", "frames/s");
        let goals = figure(section, "goals per update", "per learner");
        assert!(bound > 0.0 && training > 0.0 && goals >= 1.0, "{section}");
        let ceiling = section
            .lines()
            .any(|l| l.starts_with("ceiling, exchange free"));
        assert_eq!(ceiling, cores > 1, "{section}");
        if ceiling {
            assert!(figure(section, "ceiling, exchange free", "frames/s") > 0.0);
        }
    }

    // Where each learner's time goes: a row per core count, the backward pass taking time,
    // and a learner alone exchanging nothing (the phase is only its timer's laps).
    let header = output
        .lines()
        .find(|l| l.starts_with("| cores |") && l.contains("| backward |"))
        .unwrap_or_else(|| panic!("no phase table in:\n{output}"));
    let column = |name: &str| {
        header
            .split('|')
            .position(|c| c.trim() == name)
            .unwrap_or_else(|| panic!("no {name} column in {header}"))
    };
    let (backward, exchange) = (column("backward"), column("exchange"));
    let row = |cores: usize| -> Vec<f64> {
        let line = output
            .lines()
            .skip_while(|l| *l != header)
            .find(|l| l.starts_with(&format!("| {cores} |")))
            .unwrap_or_else(|| panic!("no phase row for {cores} cores in:\n{output}"));
        line.split('|')
            .map(|c| c.trim().parse().unwrap_or(f64::NAN))
            .collect()
    };
    let (one, two) = (row(1), row(2));
    assert!(one[backward] > 0.0 && two[backward] > 0.0, "{output}");
    assert!(one[exchange] <= 1.0, "{output}");
    assert!(two[exchange] >= 0.0, "{output}");
}
