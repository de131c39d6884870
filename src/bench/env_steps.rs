//! Environment steps per second, single-threaded: one `NavEnv` stepping with frame-stack
//! updates (frames are indices until a batch is written), and a 32-env `VecNavEnv` step with
//! and without writing the u8 observation batch. Target: ≥ 5 M steps/s for step + stack.

use std::sync::Arc;

use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};
use hausr::env::{EnvConfig, NavEnv, SceneFrames, VecNavEnv};
use hausr::scene::render::{generate, RenderOptions, DEFAULT_LAYOUT};
use hausr::scene::Action;
use rand::{Rng, SeedableRng};

fn bench_env(c: &mut Criterion) {
    let options = RenderOptions {
        width: 80,
        height: 60,
        ..RenderOptions::default()
    };
    let scene = Arc::new(generate(DEFAULT_LAYOUT, &options).expect("demo scene"));
    let goal = scene.len() / 2;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let actions: Vec<Action> = (0..4096)
        .map(|_| Action::ALL[rng.gen_range(0..4)])
        .collect();

    let mut group = c.benchmark_group("env");
    group.throughput(Throughput::Elements(actions.len() as u64));
    group.bench_function("nav_env_step", |b| {
        let mut env = NavEnv::new(scene.clone(), goal, EnvConfig::training()).unwrap();
        b.iter(|| {
            for &action in &actions {
                let outcome = env.step(action);
                if outcome.done {
                    env.reset(&mut rng);
                }
            }
            black_box(env.stack());
        })
    });

    let agents = 32;
    let goals: Vec<usize> = (0..agents)
        .map(|i| (i * 7) % scene.len())
        .filter(|&g| !scene.start_states(g).is_empty())
        .collect();
    let mut envs = VecNavEnv::new(scene.clone(), &goals, EnvConfig::training(), 0).unwrap();
    let m = envs.len();
    let step_actions: Vec<i64> = (0..m).map(|i| (i % 4) as i64).collect();
    let (mut rewards, mut dones, mut next) = (vec![0.0; m], vec![0.0; m], vec![0i64; m * 4]);
    let mut ended = Vec::new();
    group.throughput(Throughput::Elements(m as u64));
    group.bench_function("vec_env_step_32", |b| {
        b.iter(|| {
            envs.step(
                &step_actions,
                &mut rewards,
                &mut dones,
                &mut next,
                &mut ended,
            );
            ended.clear();
        })
    });
    let frames = SceneFrames::new(&scene, 110);
    let mut batch = vec![0u8; m * 4 * frames.frame_len()];
    group.bench_function("vec_env_step_32_write_110px_batch", |b| {
        b.iter(|| {
            envs.step(
                &step_actions,
                &mut rewards,
                &mut dones,
                &mut next,
                &mut ended,
            );
            ended.clear();
            envs.write_observations(&frames, &mut batch);
            black_box(&batch);
        })
    });
    group.finish();
}

criterion_group!(benches, bench_env);
criterion_main!(benches);
