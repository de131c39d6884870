//! Tests of random rooms (`--layout random`): determinism, variety, connectivity and size over
//! many seeds, and that a generated room is a scene like any other.

use hausr::scene::inspect;
use hausr::scene::render::rooms::{parse_free_cells, random_plan, DEFAULT_FREE_CELLS};
use hausr::scene::render::{generate, generate_random, Plan, RenderError, RenderOptions};
use hausr::scene::Scene;

fn small(seed: u64) -> RenderOptions {
    RenderOptions {
        width: 64,
        height: 48,
        seed,
        ..RenderOptions::default()
    }
}

/// The smallest views that still exercise every code path: for graph-only tests.
fn tiny_views(seed: u64) -> RenderOptions {
    RenderOptions {
        width: 8,
        height: 6,
        seed,
        ..RenderOptions::default()
    }
}

#[test]
fn the_same_seed_gives_the_same_plan_and_views() {
    let a = generate("random", &small(3)).unwrap();
    let b = generate("random", &small(3)).unwrap();
    assert_eq!(a.name(), "random-3");
    assert_eq!(a.len(), b.len());
    assert_eq!(a.poses(), b.poses());
    assert_eq!(a.transitions(), b.transitions());
    for state in 0..a.len() {
        assert_eq!(
            a.view(state).as_raw(),
            b.view(state).as_raw(),
            "state {state}"
        );
    }
    assert_eq!(
        random_plan(3, DEFAULT_FREE_CELLS).unwrap(),
        random_plan(3, DEFAULT_FREE_CELLS).unwrap()
    );
}

#[test]
fn different_seeds_give_different_rooms() {
    let plans: Vec<Plan> = (0..20)
        .map(|seed| random_plan(seed, DEFAULT_FREE_CELLS).unwrap())
        .collect();
    for (i, a) in plans.iter().enumerate() {
        for (j, b) in plans.iter().enumerate().skip(i + 1) {
            assert_ne!(a, b, "seeds {i} and {j} drew the same plan");
        }
    }
    // Not only the plans: the views of two seeds differ wherever they are compared.
    let a = generate("random", &small(1)).unwrap();
    let b = generate("random", &small(2)).unwrap();
    let compared = a.len().min(b.len());
    let same = (0..compared)
        .filter(|&s| a.view(s).as_raw() == b.view(s).as_raw())
        .count();
    assert_eq!(same, 0, "{same} of {compared} views are identical");
}

#[test]
fn every_room_is_connected_in_range_and_furnished() {
    let (lo, hi) = (*DEFAULT_FREE_CELLS.start(), *DEFAULT_FREE_CELLS.end());
    let mut sizes = Vec::new();
    let mut kinds = std::collections::BTreeSet::new();
    for seed in 0..20 {
        let plan = random_plan(seed, DEFAULT_FREE_CELLS).unwrap();
        let free = plan.free_count();
        assert!(
            (lo..=hi).contains(&free),
            "seed {seed}: {free} free cells\n{plan}"
        );
        let furniture = (0..plan.height() as i64)
            .flat_map(|r| (0..plan.width() as i64).map(move |c| (c, r)))
            .map(|(c, r)| plan.cell(c, r))
            .filter(|cell| cell.is_furniture())
            .inspect(|cell| {
                kinds.insert(cell.symbol());
            })
            .count();
        assert!(
            furniture >= 3,
            "seed {seed}: {furniture} furniture cells\n{plan}"
        );
        let scene = hausr::scene::render::render_scene(&plan, "room", &tiny_views(seed)).unwrap();
        assert_eq!(scene.len(), free * 4);
        assert_eq!(
            scene.distances().unreachable_pairs(),
            0,
            "seed {seed}\n{plan}"
        );
        sizes.push(free);
    }
    // The family spans the range rather than sitting at one size, and uses much of the legend.
    let (min, max) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
    assert!(max - min >= 10, "sizes {sizes:?}");
    assert!(kinds.len() >= 12, "furniture kinds {kinds:?}");
}

#[test]
fn other_sizes_can_be_asked_for_and_bad_ranges_are_refused() {
    let range = parse_free_cells("80..120").unwrap();
    assert_eq!(range, 80..=120);
    assert_eq!(parse_free_cells("20..=25").unwrap(), 20..=25);
    assert_eq!(parse_free_cells("40").unwrap(), 40..=40);
    for seed in 0..4 {
        let plan = random_plan(seed, range.clone()).unwrap();
        assert!(range.contains(&plan.free_count()), "seed {seed}\n{plan}");
        let scene = generate_random(range.clone(), &tiny_views(seed)).unwrap();
        assert_eq!(scene.distances().unreachable_pairs(), 0, "seed {seed}");
    }
    for bad in ["60..30", "3..5", "30..5000", "many", "10..x"] {
        assert!(parse_free_cells(bad).is_err(), "{bad}");
    }
    match random_plan(0, std::ops::RangeInclusive::new(50, 10)) {
        Err(RenderError::Options(message)) => assert!(message.contains("minimum"), "{message}"),
        other => panic!("{other:?}"),
    }
    // The built-ins are untouched and "random" is listed among the layouts.
    match generate("castle", &tiny_views(0)) {
        Err(RenderError::UnknownLayout { known, .. }) => assert!(known.ends_with("random")),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_random_room_round_trips_through_an_archive_and_inspects() {
    let scene = generate("random", &small(5)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for name in ["room.zip", "room.tar.gz"] {
        let path = dir.path().join(name);
        scene.save(&path).unwrap();
        let back = Scene::load(&path).unwrap();
        assert_eq!(back.name(), scene.name());
        assert_eq!(back.poses(), scene.poses());
        assert_eq!(back.transitions(), scene.transitions());
        for state in 0..scene.len() {
            assert_eq!(back.view(state).as_raw(), scene.view(state).as_raw());
        }
    }
    let summary = inspect::summarize(&scene);
    assert_eq!(summary.states, scene.len());
    assert_eq!(summary.unreachable_pairs, 0);
    assert_eq!((summary.view_width, summary.view_height), (64, 48));

    // The CLI writes the same scene and `scene inspect` reads it.
    let path = dir.path().join("cli.zip");
    let hausr = env!("CARGO_BIN_EXE_hausr");
    let out = std::process::Command::new(hausr)
        .args(["scene", "generate", "--layout", "random", "--seed", "5"])
        .args(["--width", "64", "--height", "48", "-o"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let printed = String::from_utf8_lossy(&out.stdout);
    let plan = random_plan(5, DEFAULT_FREE_CELLS).unwrap().to_string();
    assert!(printed.contains(&plan), "the plan is printed:\n{printed}");
    let written = Scene::load(&path).unwrap();
    assert_eq!(written.transitions(), scene.transitions());
    for state in 0..scene.len() {
        assert_eq!(written.view(state).as_raw(), scene.view(state).as_raw());
    }
    let out = std::process::Command::new(hausr)
        .args(["scene", "inspect", "--json"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["states"], scene.len());
    assert_eq!(json["unreachable_pairs"], 0);
}
