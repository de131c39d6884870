//! Tests of the built-in scene renderer: floor plans, the state graph, determinism, speed and
//! whether views tell states apart.

use std::time::Instant;

use hausr::scene::render::{
    generate, render_scene, Plan, PlanError, RenderError, RenderOptions, Renderer, DEFAULT_LAYOUT,
};
use hausr::scene::{Action, Scene, GRID_SIZE};
use image::imageops::{grayscale, resize, FilterType};

fn small(seed: u64) -> RenderOptions {
    RenderOptions {
        width: 64,
        height: 48,
        seed,
        ..RenderOptions::default()
    }
}

/// The smallest views that still exercise every code path: for graph-only tests.
fn tiny_views() -> RenderOptions {
    RenderOptions {
        width: 8,
        height: 6,
        ..RenderOptions::default()
    }
}

#[test]
fn builtin_layouts_have_the_documented_state_counts() {
    let expected = [
        ("bathroom", 180),
        ("kitchen", 360),
        ("flat", 436),
        ("tiny", 40),
    ];
    assert_eq!(Plan::builtin_names().len(), expected.len());
    assert_eq!(Plan::builtin_names()[0], DEFAULT_LAYOUT);
    for (name, states) in expected {
        let plan = Plan::builtin(name).unwrap();
        assert_eq!(plan.free_count() * 4, states, "{name}");
        let scene = generate(name, &tiny_views()).unwrap();
        assert_eq!(scene.len(), states, "{name}");
        assert_eq!(scene.name(), name);
        assert_eq!(scene.view_size(), (8, 6));
    }
    let bathroom = Plan::builtin("bathroom").unwrap().free_count() * 4;
    assert!((170..=190).contains(&bathroom));
    let kitchen = Plan::builtin("kitchen").unwrap().free_count() * 4;
    assert!((300..=500).contains(&kitchen));
    let flat = Plan::builtin("flat").unwrap().free_count() * 4;
    assert!((400..=600).contains(&flat));
    let tiny = Plan::builtin("tiny").unwrap().free_count();
    assert!((8..=12).contains(&tiny));
}

#[test]
fn every_state_of_every_builtin_reaches_every_other() {
    for name in Plan::builtin_names() {
        let scene = generate(name, &tiny_views()).unwrap();
        assert_eq!(scene.distances().unreachable_pairs(), 0, "{name}");
    }
}

fn forward_offset(heading: u16) -> (f32, f32) {
    let h = f32::from(heading).to_radians();
    (h.sin() * GRID_SIZE, h.cos() * GRID_SIZE)
}

fn same_place(a: (f32, f32), b: (f32, f32)) -> bool {
    (a.0 - b.0).abs() < 1e-4 && (a.1 - b.1).abs() < 1e-4
}

#[test]
fn transitions_follow_the_heading_convention() {
    let scene = generate("bathroom", &tiny_views()).unwrap();
    let cells: Vec<(f32, f32)> = scene.poses().iter().map(|p| (p.x, p.z)).collect();
    let mut blocked_forward = 0;
    for state in 0..scene.len() {
        let pose = scene.pose(state);
        // Turns always succeed, keep the place and cycle 0 → 90 → 180 → 270 on the right.
        let right = scene.transitions()[state][Action::TurnRight.index()].unwrap() as usize;
        let left = scene.transitions()[state][Action::TurnLeft.index()].unwrap() as usize;
        assert_eq!(scene.pose(right).heading, (pose.heading + 90) % 360);
        assert_eq!(scene.pose(left).heading, (pose.heading + 270) % 360);
        assert!(same_place(cells[right], cells[state]));
        let mut s = state;
        for _ in 0..4 {
            s = scene.step(s, Action::TurnRight);
        }
        assert_eq!(s, state);
        assert_eq!(scene.step(right, Action::TurnLeft), state);

        // Forward moves half a metre along the heading when the target is free.
        let (dx, dz) = forward_offset(pose.heading);
        let ahead = (pose.x + dx, pose.z + dz);
        let free_ahead = cells.iter().any(|&c| same_place(c, ahead));
        match scene.transitions()[state][Action::MoveForward.index()] {
            Some(next) => {
                let next = next as usize;
                assert!(same_place(cells[next], ahead), "state {state}");
                assert_eq!(scene.pose(next).heading, pose.heading);
                assert_eq!(scene.step(next, Action::MoveBackward), state);
            }
            None => {
                assert!(
                    !free_ahead,
                    "state {state}: forward blocked but the cell ahead is free"
                );
                assert_eq!(scene.step(state, Action::MoveForward), state);
                blocked_forward += 1;
            }
        }
        let behind = (pose.x - dx, pose.z - dz);
        match scene.transitions()[state][Action::MoveBackward.index()] {
            Some(next) => assert!(same_place(cells[next as usize], behind)),
            None => assert!(!cells.iter().any(|&c| same_place(c, behind))),
        }
    }
    assert!(blocked_forward > 20, "walls block some forward moves");
}

#[test]
fn facing_a_wall_blocks_forward_and_heading_zero_faces_up_the_map() {
    let plan = Plan::parse(
        "
#####
#...#
#.C.#
#####
",
    )
    .unwrap();
    let scene = render_scene(&plan, "box", &tiny_views()).unwrap();
    // Free cells in reading order: (1,1) (2,1) (3,1) (1,2) (3,2); 4 headings each.
    assert_eq!(scene.len(), 20);
    let state = |cell: usize, heading: u16| cell * 4 + (heading / 90) as usize;
    // Top-left cell facing north (a wall): blocked; facing east: to (2,1).
    assert_eq!(scene.transitions()[state(0, 0)][0], None);
    assert_eq!(scene.step(state(0, 90), Action::MoveForward), state(1, 90));
    // Row 2 is below row 1 on the map, so it is half a metre further south (lower z).
    assert!((scene.pose(state(3, 0)).z + GRID_SIZE - scene.pose(state(0, 0)).z).abs() < 1e-6);
    assert_eq!(scene.step(state(3, 0), Action::MoveForward), state(0, 0));
    // The cabinet blocks moving east from (1,2).
    assert_eq!(scene.transitions()[state(3, 90)][0], None);
    assert_eq!(
        scene.pose(state(1, 0)).x - scene.pose(state(0, 0)).x,
        GRID_SIZE
    );
}

#[test]
fn same_seed_same_pixels_other_seed_other_pixels() {
    let a = generate("tiny", &small(7)).unwrap();
    let b = generate("tiny", &small(7)).unwrap();
    let c = generate("tiny", &small(8)).unwrap();
    assert_eq!(a.len(), b.len());
    for state in 0..a.len() {
        assert_eq!(
            a.view(state).as_raw(),
            b.view(state).as_raw(),
            "state {state}"
        );
    }
    let differing = (0..a.len())
        .filter(|&s| a.view(s).as_raw() != c.view(s).as_raw())
        .count();
    assert_eq!(differing, a.len(), "a new seed changes every view");
    // The parallel scene render matches single views from a renderer.
    let plan = Plan::builtin("tiny").unwrap();
    let renderer = Renderer::new(&plan, &small(7)).unwrap();
    let (column, row) = plan.free_cells()[3];
    assert_eq!(
        renderer.view(column, row, 180).as_raw(),
        a.view(3 * 4 + 2).as_raw()
    );
}

/// Fraction of states whose 42×42 grayscale view differs from every other state's by a mean
/// absolute difference above `threshold` (in 0–255 levels), and the smallest such difference.
fn distinguishable(scene: &Scene, side: u32, threshold: f64) -> (f64, f64) {
    let small: Vec<Vec<u8>> = scene
        .views()
        .map(|v| resize(&grayscale(v), side, side, FilterType::Triangle).into_raw())
        .collect();
    let n = small.len();
    let mut nearest = vec![f64::MAX; n];
    for i in 0..n {
        for j in i + 1..n {
            let sum: u64 = small[i]
                .iter()
                .zip(&small[j])
                .map(|(&a, &b)| u64::from(a.abs_diff(b)))
                .sum();
            let mean = sum as f64 / small[i].len() as f64;
            nearest[i] = nearest[i].min(mean);
            nearest[j] = nearest[j].min(mean);
        }
    }
    let apart = nearest.iter().filter(|&&d| d > threshold).count();
    let min = nearest.iter().copied().fold(f64::MAX, f64::min);
    (apart as f64 / n as f64, min)
}

#[test]
fn full_size_bathroom_renders_quickly_and_tells_states_apart() {
    let start = Instant::now();
    let scene = generate(DEFAULT_LAYOUT, &RenderOptions::default()).unwrap();
    let elapsed = start.elapsed();
    println!(
        "bathroom: {} states at 400x300 rendered in {:.2} s on {} threads",
        scene.len(),
        elapsed.as_secs_f64(),
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    assert_eq!(scene.len(), 180);
    assert_eq!(scene.view_size(), (400, 300));
    for side in [42, 84] {
        for threshold in [2.0, 5.0, 10.0] {
            let (fraction, min) = distinguishable(&scene, side, threshold);
            println!(
                "bathroom at {side}x{side} grayscale: {:.1}% of states differ from every other by > {threshold}/255 (closest pair {min:.2}/255)",
                fraction * 100.0
            );
            if threshold == 2.0 {
                assert!(
                    fraction >= 0.9,
                    "{side}px: only {:.1}% distinguishable",
                    fraction * 100.0
                );
            }
        }
    }
}

#[test]
fn low_resolution_views_still_tell_most_states_apart() {
    let scene = generate("kitchen", &small(3)).unwrap();
    let (fraction, _) = distinguishable(&scene, 42, 2.0);
    println!("kitchen 64x48 seed 3 -> 42x42: {:.1}%", fraction * 100.0);
    assert!(fraction >= 0.9);
}

#[test]
fn plan_errors_name_the_position() {
    let err = Plan::parse("#####\n#..#\n#.?.#\n#####").unwrap_err();
    assert_eq!(
        err,
        PlanError::UnknownCharacter {
            line: 3,
            column: 3,
            character: '?'
        }
    );
    let message = err.to_string();
    assert!(message.contains("line 3, column 3"), "{message}");
    assert!(message.contains("'B' bathtub"), "{message}");
    // Positions count in the original text, blank lines and indentation included.
    let err = Plan::parse("\n\n    ###\n    #.\t\n").unwrap_err();
    assert_eq!(
        err,
        PlanError::UnknownCharacter {
            line: 4,
            column: 7,
            character: '\t'
        }
    );
    assert_eq!(Plan::parse("").unwrap_err(), PlanError::Empty);
    assert_eq!(Plan::parse("   \n  \n").unwrap_err(), PlanError::Empty);
    assert_eq!(
        Plan::parse("###\n#B#\n###").unwrap_err(),
        PlanError::NoFreeCell
    );
    let huge = ".".repeat(600);
    assert!(matches!(
        Plan::parse(&huge),
        Err(PlanError::TooLarge { .. })
    ));
}

#[test]
fn open_and_ragged_plans_are_walled_in() {
    // No walls drawn at all and rows of different lengths: outside is wall.
    let plan = Plan::parse("...\n.\n..").unwrap();
    assert_eq!((plan.width(), plan.height()), (3, 3));
    assert_eq!(plan.free_count(), 6);
    let scene = render_scene(&plan, "open", &tiny_views()).unwrap();
    assert_eq!(scene.len(), 24);
    // From the top-left cell facing north or west there is nothing but wall.
    assert_eq!(scene.transitions()[0][Action::MoveForward.index()], None);
    assert_eq!(scene.transitions()[3][Action::MoveForward.index()], None);
    // Indentation common to all lines is not part of the plan.
    let indented = Plan::parse("\n    ###\n    #.#\n    ###\n").unwrap();
    assert_eq!(indented.width(), 3);
    assert_eq!(indented.to_string(), "###\n#.#\n###\n");
}

#[test]
fn plans_print_back_to_what_parses_to_them() {
    for name in Plan::builtin_names() {
        let plan = Plan::builtin(name).unwrap();
        assert_eq!(Plan::parse(&plan.to_string()).unwrap(), plan, "{name}");
    }
}

#[test]
fn a_custom_plan_with_every_object_renders() {
    let plan = Plan::parse(
        "
##WWMMAANN####
#BB.T.S..KKSK#
#....,,,,....+
#CF.VXOO.DDR.#
#,,.....,....#
#EE.H.Y.P..L.#
##############
",
    )
    .unwrap();
    let options = RenderOptions {
        width: 48,
        height: 36,
        seed: 11,
        fov_degrees: 70.0,
    };
    let scene = render_scene(&plan, "everything", &options).unwrap();
    assert_eq!(scene.len(), plan.free_count() * 4);
    assert_eq!(scene.name(), "everything");
    assert_eq!(scene.view_size(), (48, 36));
    // Views are pictures, not blank frames, and no two are the same (some face a fridge door
    // from a quarter metre away, so single views may be nearly uniform).
    let mut raws: Vec<&[u8]> = scene.views().map(|v| v.as_raw().as_slice()).collect();
    let flat = raws
        .iter()
        .filter(|raw| {
            let (lo, hi) = raw
                .iter()
                .fold((255u8, 0u8), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            hi - lo < 40
        })
        .count();
    assert!(
        flat * 10 < scene.len(),
        "{flat} of {} views are nearly flat",
        scene.len()
    );
    raws.sort();
    raws.dedup();
    assert_eq!(raws.len(), scene.len(), "two states have identical views");
}

#[test]
fn bad_layouts_and_options_are_rejected() {
    match generate("castle", &tiny_views()) {
        Err(RenderError::UnknownLayout { name, known }) => {
            assert_eq!(name, "castle");
            for builtin in Plan::builtin_names() {
                assert!(known.contains(builtin));
            }
        }
        other => panic!("expected UnknownLayout, got {other:?}"),
    }
    let message = generate("castle", &tiny_views()).unwrap_err().to_string();
    assert!(
        message.contains("bathroom, kitchen, flat, tiny"),
        "{message}"
    );
    for bad in [
        RenderOptions {
            width: 0,
            ..tiny_views()
        },
        RenderOptions {
            height: 5000,
            ..tiny_views()
        },
        RenderOptions {
            fov_degrees: 0.0,
            ..tiny_views()
        },
        RenderOptions {
            fov_degrees: f32::NAN,
            ..tiny_views()
        },
    ] {
        assert!(
            matches!(generate("tiny", &bad), Err(RenderError::Options(_))),
            "{bad:?}"
        );
    }
    assert_eq!(
        RenderOptions::default(),
        RenderOptions {
            width: 400,
            height: 300,
            seed: 0,
            fov_degrees: 90.0
        }
    );
}

/// Writes sample views of every built-in layout, one sheet per layout (four headings a row),
/// to `$TMPDIR/hausr-render`: `cargo test --test integration -- --ignored render::`, `SEED=n` for another
/// palette.
#[test]
#[ignore]
fn write_sample_views() {
    let dir = std::env::temp_dir().join("hausr-render");
    std::fs::create_dir_all(&dir).unwrap();
    let seed: u64 = std::env::var("SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let options = RenderOptions {
        seed,
        ..RenderOptions::default()
    };
    for layout in Plan::builtin_names() {
        let plan = Plan::builtin(layout).unwrap();
        let renderer = Renderer::new(&plan, &options).unwrap();
        let free = plan.free_cells();
        let picks: Vec<_> = free
            .iter()
            .enumerate()
            .step_by((free.len() / 5).max(1))
            .take(5)
            .collect();
        let (w, h) = (options.width, options.height);
        let mut sheet = image::RgbImage::new(4 * w, picks.len() as u32 * h);
        for (y, (k, &(column, row))) in picks.iter().enumerate() {
            for (x, heading) in [0u16, 90, 180, 270].into_iter().enumerate() {
                let view = renderer.view(column, row, heading);
                view.save(dir.join(format!("{layout}_{seed}_{k}_{heading}.png")))
                    .unwrap();
                image::imageops::replace(
                    &mut sheet,
                    &view,
                    (x as u32 * w).into(),
                    (y as u32 * h).into(),
                );
            }
        }
        sheet
            .save(dir.join(format!("sheet_{layout}_{seed}.png")))
            .unwrap();
    }
}
