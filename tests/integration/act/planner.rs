//! The planner method over real HTTP: a `planner` job on the tiny scene writes its checkpoint in
//! seconds, `/act` episodes walk it to their goals on views a camera at another exposure
//! took, and its bad requests are 422s that name the fault.

use super::*;

/// Queues a planner job for `goals` of `scene` and waits for its checkpoint's id.
async fn planner_checkpoint(server: &TestServer, scene: &str, goals: &[usize]) -> String {
    let body =
        json!({"kind": "planner", "scene": scene, "goals": goals, "config": {"resolution": 40}});
    let job = server.created("/jobs", |r| r.json(&body)).await;
    let job = job["id"].as_str().unwrap().to_owned();
    let done = common::provision::wait_for_job(server, &job).await;
    assert_eq!(done["status"], "succeeded", "the planner job: {done}");
    done["output_checkpoint"]
        .as_str()
        .expect("a checkpoint")
        .to_owned()
}

/// The view of `state` as a camera exposed 20 % darker sees it.
fn darker_view(scene: &Scene, state: usize) -> image::RgbImage {
    let mut view = scene.view(state).clone();
    for v in view.iter_mut() {
        *v = (f32::from(*v) * 0.8) as u8;
    }
    view
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_planner_walks_its_scene_to_the_goal_and_says_where_it_is() {
    let server = TestServer::start().await;
    let scene_id = server
        .created("/scenes", |r| r.body(common::tiny_zip().to_vec()))
        .await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let checkpoint = planner_checkpoint(&server, &scene_id, &[0, 21]).await;
    let meta: Value = server
        .get(&format!("/checkpoints/{checkpoint}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(meta["method"], "planner", "{meta}");
    let weights: Value = server
        .get(&format!("/checkpoints/{checkpoint}/weights"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(weights["scene"], json!(scene_id), "{weights}");

    let scene = tiny_scene();
    for (start, goal) in [(7usize, 0usize), (30, 21), (13, 0)] {
        walk_to(&server, &checkpoint, start, goal).await;
    }

    // A window request localises from its frames alone; a step may say what the robot did.
    let frames: Vec<String> = [5, 6, 7, 11].map(|s| png(scene.view(s))).into();
    let window = server
        .act_ok(&json!({"checkpoint": checkpoint, "frames": frames, "goal": {"state": 0}}))
        .await;
    assert_eq!(window["localisation"]["state"], json!(11), "{window}");
    let started = server
        .act_ok(&json!({"checkpoint": checkpoint, "frame": png(scene.view(11)), "goal": {"state": 0}, "episode": "new"}))
        .await;
    let episode = started["episode"].as_str().unwrap();
    let turned = scene.step(11, Action::TurnLeft);
    let step = server
        .act_ok(
            &json!({"episode": episode, "frame": png(scene.view(turned)), "taken": "turn_left"}),
        )
        .await;
    assert_eq!(step["localisation"]["state"], json!(turned), "{step}");

    // A frame like no place of the room lowers nothing silently: it says so.
    let black = image::RgbImage::new(64, 48);
    let dark = server
        .act_ok(&json!({"episode": episode, "frame": png(&black)}))
        .await;
    assert_eq!(dark["localisation"]["far"], true, "{dark}");
    assert!(
        dark["warnings"][0].as_str().unwrap().contains("no place"),
        "{dark}"
    );

    // Evaluated like any checkpoint.
    let body = json!({"kind": "evaluate", "checkpoint": checkpoint, "config": {"episodes": 10}});
    let job = server.created("/jobs", |r| r.json(&body)).await;
    let done = common::provision::wait_for_job(&server, job["id"].as_str().unwrap()).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let evaluation: Value = server
        .get(&format!("/checkpoints/{checkpoint}/evaluation"))
        .await
        .json()
        .await
        .unwrap();
    let mean = &evaluation["report"]["trained_mean"];
    assert_eq!(mean["success_rate"], 1.0, "{evaluation}");
    assert_eq!(mean["stopped_success_rate"], 1.0, "{evaluation}");
}

/// A planner episode from `start` to `goal` over `/act`, one darker view a step: each answer
/// is certain of its action, the walk stays near the shortest path, and it arrives at the goal
/// knowing where it is.
async fn walk_to(server: &TestServer, checkpoint: &str, start: usize, goal: usize) {
    let scene = tiny_scene();
    let shortest = scene.distance(start, goal).unwrap();
    let first = server
        .act_ok(&json!({"checkpoint": checkpoint, "frame": png(&darker_view(&scene, start)), "goal": {"state": goal}, "episode": "new"}))
        .await;
    assert!(first["value"].is_null(), "{first}");
    let episode = first["episode"].as_str().unwrap().to_owned();
    let (mut state, mut answer, mut steps) = (start, first, 0);
    while !answer["arrived"].as_bool().unwrap() {
        let action = Action::from_name(answer["action"].as_str().unwrap()).unwrap();
        assert_eq!(
            probabilities(&answer)[action.index()],
            1.0,
            "the planner's probabilities are on its action: {answer}"
        );
        state = scene.step(state, action);
        steps += 1;
        assert!(
            steps <= 3 * shortest + 10,
            "lost from {start} to {goal}: {answer}"
        );
        answer = server
            .act_ok(&json!({"episode": episode, "frame": png(&darker_view(&scene, state))}))
            .await;
    }
    assert_eq!(state, goal, "arrived away from the goal: {answer}");
    let localisation = &answer["localisation"];
    assert_eq!(localisation["state"], json!(goal), "{answer}");
    assert_eq!(localisation["goal_state"], json!(goal));
    assert!(
        localisation["confidence"].as_f64().unwrap() > 0.5,
        "{answer}"
    );
    assert_eq!(answer["arrival"]["signal"], "goal-belief");
}

/// A scene whose every move is blocked has nothing to plan on: the submission says so, and
/// no job is queued.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_planner_job_on_a_scene_without_transitions_is_refused_at_submission() {
    let server = TestServer::start().await;
    let tiny = tiny_scene();
    let stuck = Scene::on_grid(
        "stuck",
        "stuck",
        tiny.poses().to_vec(),
        vec![[None; 4]; tiny.len()],
        tiny.views().cloned().collect(),
        tiny.grid_size(),
    )
    .unwrap();
    let zip = common::scene_zip(&stuck);
    let scene = server.created("/scenes", |r| r.body(zip)).await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let detail = problem(
        server
            .post_json(
                "/jobs",
                &json!({"kind": "planner", "scene": scene, "goals": [0]}),
            )
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(
        detail.contains("no transitions") && detail.contains("'stuck'"),
        "{detail}"
    );
    let jobs: Value = server.get("/jobs").await.json().await.unwrap();
    assert_eq!(jobs["jobs"], json!([]), "{jobs}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_planner_requests_are_422s_that_name_the_problem() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let other = server
        .created("/scenes", |r| r.body(common::tiny_zip().to_vec()))
        .await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let refused = |body: Value| {
        let server = &server;
        async move {
            problem(
                server.post_json("/jobs", &body).await,
                StatusCode::UNPROCESSABLE_ENTITY,
            )
            .await
        }
    };
    let no_goals = refused(json!({"kind": "planner", "scene": other})).await;
    assert!(no_goals.contains("no goals"), "{no_goals}");
    let foreign = refused(json!({"kind": "planner", "scene": other, "goals": [p.goal]})).await;
    assert!(
        foreign.contains(&p.goal) || foreign.contains("scene"),
        "{foreign}"
    );
    let with_checkpoint = refused(
        json!({"kind": "planner", "scene": other, "goals": [0], "checkpoint": p.checkpoint}),
    )
    .await;
    assert!(
        with_checkpoint.contains("takes no checkpoint"),
        "{with_checkpoint}"
    );
    let bad_setting = refused(
        json!({"kind": "planner", "scene": other, "goals": [0], "config": {"planner_slip": 2.0}}),
    )
    .await;
    assert!(bad_setting.contains("planner_slip"), "{bad_setting}");

    let checkpoint = planner_checkpoint(&server, &other, &[0]).await;
    let finetune =
        refused(json!({"kind": "finetune", "checkpoint": checkpoint, "goals": [0]})).await;
    assert!(finetune.contains("is a planner"), "{finetune}");
    let scene = tiny_scene();
    let act = |body: Value| {
        let server = &server;
        async move { problem(server.act(&body).await, StatusCode::UNPROCESSABLE_ENTITY).await }
    };
    let goal_elsewhere =
        act(json!({"checkpoint": checkpoint, "frame": png(scene.view(3)), "goal": p.goal})).await;
    assert!(goal_elsewhere.contains("maps scene"), "{goal_elsewhere}");
    let room_elsewhere = act(json!({"checkpoint": checkpoint, "scene": p.scene, "frame": png(scene.view(3)), "goal": {"state": 0}})).await;
    assert!(
        room_elsewhere.contains("walks the scene it maps"),
        "{room_elsewhere}"
    );
    let no_goal = act(json!({"checkpoint": checkpoint, "frame": png(scene.view(3))})).await;
    assert!(no_goal.contains("\"goal\" is required"), "{no_goal}");
    let outside =
        act(json!({"checkpoint": checkpoint, "frame": png(scene.view(3)), "goal": {"state": 999}}))
            .await;
    assert!(outside.contains("not in scene"), "{outside}");
    let taken = act(json!({"checkpoint": checkpoint, "frame": png(scene.view(3)), "goal": {"state": 0}, "taken": "jump"})).await;
    assert!(taken.contains("\"taken\""), "{taken}");
}
