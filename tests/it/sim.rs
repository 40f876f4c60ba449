//! The simulated cell: the renderer against a ray cast, the camera pose, sessions through a
//! bag, the benchmark, and the robot and camera behind the driver traits.

use super::util::*;
use hydra::observe::depth_from_image;

#[test]
fn rendered_depth_agrees_with_a_parry3d_ray_cast() {
    use parry3d::query::{Ray, RayCast};
    let cell = sim_cell("ideal", 5);
    let mut rng = Rng::new(6);
    let mut checked = 0;
    for _ in 0..3 {
        let q = hydra::sim::cell::random_configuration(&cell.robot, 0.15, &mut rng);
        let scene = cell.scene(&q);
        let frame = cell.render(&q);
        let to_cam = cell.t_base_camera.inverse();
        let mut verts = Vec::new();
        let mut idx = Vec::new();
        for t in &scene.triangles {
            let n = verts.len() as u32;
            for v in t {
                let c = to_cam * v;
                verts.push(parry3d::math::Vector::new(
                    c.x as f32, c.y as f32, c.z as f32,
                ));
            }
            idx.push([n, n + 1, n + 2]);
        }
        let mesh = parry3d::shape::TriMesh::new(verts, idx).unwrap();
        let k = &cell.camera;
        let robot_pixels: Vec<usize> = (0..frame.object.len())
            .filter(|&i| frame.object[i] == hydra::sim::scene::ROBOT)
            .collect();
        for s in 0..400 {
            // Half on the robot, half anywhere.
            let i = if s % 2 == 0 {
                robot_pixels[rng.below(robot_pixels.len())]
            } else {
                rng.below(frame.depth.len())
            };
            let (u, v) = ((i % k.width) as f64, (i / k.width) as f64);
            let dir = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
            let n = dir.norm();
            let ray = Ray::new(
                parry3d::math::Vector::ZERO,
                parry3d::math::Vector::new(
                    (dir.x / n) as f32,
                    (dir.y / n) as f32,
                    (dir.z / n) as f32,
                ),
            );
            let hit = mesh.cast_local_ray(&ray, 100.0, true).map(|t| t as f64 / n);
            match (hit, frame.depth[i]) {
                (Some(z), d) if d.is_finite() => {
                    assert!((z - d).abs() < 1e-4, "pixel ({u}, {v}): ray {z} render {d}");
                    checked += 1;
                }
                (None, d) => assert!(d.is_nan(), "pixel ({u}, {v}): render {d}, ray missed"),
                (Some(z), _) => panic!("pixel ({u}, {v}): ray hit at {z}, render empty"),
            }
        }
    }
    assert!(checked > 600, "{checked}");
}

#[test]
fn optical_frame_looks_at_its_target() {
    let eye = Point3::new(1.2, 0.3, 0.8);
    let at = Point3::new(0.0, 0.0, 0.4);
    let t = hydra::sim::cell::look_at(eye, at, 0.0);
    let p = t.inverse() * at;
    assert!(p.x.abs() < 1e-12 && p.y.abs() < 1e-12 && p.z > 0.0);
    // Image "down" (+y) points down in the world.
    let down = t.rotation * Vector3::y();
    assert!(down.z < 0.0);
}

#[test]
fn simulated_session_round_trips_through_a_bag() {
    let dir = tmp("sim");
    let bag = dir.join("sim.mcap");
    let mut cfg = sim_config();
    cfg.sim.configurations = 5;
    let out = hydra::sim::job::run_sim(
        &cfg.robot,
        &cfg.sim,
        &hydra::commands::pipeline(&cfg),
        cfg.sim.camera,
        Some(&bag),
        3,
    )
    .unwrap();
    assert!(
        out.translation_error_mm < 2.0 && out.rotation_error_deg < 0.1,
        "{} mm {} deg",
        out.translation_error_mm,
        out.rotation_error_deg
    );
    // `hydra sim --output` bags are rosbag2's too: rosbags and Foxglove's mcap read them.
    let report = read_bag_with_peers(&bag);
    assert!(
        report["topics"]["/joint_states"]["decoded"]
            .as_u64()
            .unwrap()
            > 0
    );
    let truth: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(hydra::sim::record::sidecar_path(&bag)).unwrap(),
    )
    .unwrap();
    assert_eq!(truth["parent_frame"], "link_base");
    let replay = run(
        &cfg,
        &OfflineOptions {
            recording: Some(bag.clone()),
            seed: Some(3),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(
        replay.configurations_used,
        (0..5).collect::<Vec<_>>(),
        "the dwells are found again"
    );
    let (dt, dr) = difference(&iso(&replay), &iso(&out.result));
    assert!(
        dt < 1e-6 && dr < 1e-6,
        "bag replay differs from the in-memory session: {dt} mm {dr} deg"
    );
}

#[test]
fn small_benchmark_preset() {
    let cfg = sim_config();
    let sections = hydra::sim::bench::BenchSections {
        sim: &cfg.sim,
        mesh_points: cfg.robot.mesh_points,
        pipeline: hydra::commands::pipeline(&cfg),
    };
    let report = hydra::sim::bench::run(&sections, &cfg.bench.small(), 0, |_| {}).unwrap();
    assert_eq!(report.runs.len(), 3);
    for r in &report.runs {
        assert!(r.success, "{r:?}");
        assert!(r.task_error_mm.is_finite() && r.task_error_px.is_finite());
    }
    assert!(report
        .table()
        .contains("success = translation error <= 10 mm"));
    let png = tmp("plot").join("bench.png");
    hydra::plot::bench::write(&png, &report).unwrap();
    assert_picture(&png, hydra::plot::bench::SIZE, 1);
}

#[tokio::test(start_paused = true)]
async fn simulated_robot_and_camera_behind_the_driver_traits() {
    use drivers::{Camera, MoveOutcome, Robot as _, Tolerances};
    use hydra::sim::devices::SimRobot;
    use std::sync::Arc;
    use std::time::Duration;

    let cell = Arc::new(sim_cell("d435", 5));
    let mut rng = Rng::new(12);
    let q0 = hydra::sim::cell::random_configuration(&cell.robot, 0.15, &mut rng);
    let robot = SimRobot::spawn(cell.clone(), &q0, 0.5, 1);
    let names = robot.joint_names();
    assert_eq!(names.len(), 7);

    // Joint states at 100 Hz, and the peak speed during a move under half the URDF limits.
    let mut rx = robot.joint_states();
    let watcher = tokio::spawn(async move {
        let (mut count, mut vmax) = (0usize, 0.0f64);
        let until = tokio::time::Instant::now() + Duration::from_secs(3);
        while tokio::time::Instant::now() < until && rx.changed().await.is_ok() {
            count += 1;
            vmax = rx
                .borrow()
                .velocity
                .iter()
                .fold(vmax, |m, v| m.max(v.abs()));
        }
        (count, vmax)
    });
    let goal_all = hydra::sim::cell::random_configuration(&cell.robot, 0.15, &mut rng);
    let goal = cell.robot.actuated_values(&goal_all);
    let t = tokio::time::Instant::now();
    let outcome = robot
        .move_to(&goal, Duration::from_millis(100), &Tolerances::default())
        .await
        .unwrap();
    assert_eq!(outcome, MoveOutcome::Reached);
    let limit = cell
        .robot
        .joints
        .iter()
        .filter(|j| j.is_actuated())
        .map(|j| j.velocity)
        .fold(f64::INFINITY, f64::min);
    let (count, vmax) = watcher.await.unwrap();
    assert!(count >= 250, "{count} joint states in 3 s");
    assert!(
        vmax > 0.0 && vmax <= 0.5 * limit * 1.0001,
        "peak {vmax} rad/s, limit {limit}"
    );
    assert!(t.elapsed() >= Duration::from_millis(100));
    let now = robot.true_joint_values();
    let reached = cell.robot.actuated_values(&now);
    for (a, b) in reached.iter().zip(&goal) {
        assert!((a - b).abs() < 1e-9);
    }

    // Goals outside the limits are refused; `stop` aborts a move.
    let mut bad = goal.clone();
    bad[1] = 10.0;
    assert!(robot
        .move_to(&bad, Duration::from_secs(1), &Tolerances::default())
        .await
        .unwrap_err()
        .to_string()
        .contains("outside its limits"));
    let back = cell.robot.actuated_values(&q0);
    let tol = Tolerances::default();
    let (outcome, _) = tokio::join!(robot.move_to(&back, Duration::from_secs(5), &tol), async {
        tokio::time::sleep(Duration::from_secs(1)).await;
        robot.stop().await.unwrap()
    });
    assert_eq!(outcome.unwrap(), MoveOutcome::Aborted("stopped".into()));

    // The camera renders the cell where the robot is.
    let camera = robot.camera(30.0, 2);
    let a = camera.next_frame().await.unwrap();
    let b = camera.next_frame().await.unwrap();
    assert!(b.stamp > a.stamp);
    assert_eq!(a.frame_id, "camera_color_optical_frame");
    assert_eq!((a.depth.width, a.depth.height), (1280, 720));
    let d = depth_from_image(&a.depth, "sim").unwrap();
    assert!(d.z.iter().filter(|z| z.is_finite()).count() > 100_000);
}

/// A real camera does not wait for the host's computations: while a long parallel job holds
/// the process's shared pool (a calibration, another session in the same process), the
/// simulated camera still delivers its frames, each well within the cell's frame timeout
/// (`cell.frame_timeout`, 3 s by default). On the shared pool a frame waited until the job
/// ended (8.1 s here, 0.4 s on its own threads).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_simulated_camera_keeps_its_frames_while_the_shared_pool_is_busy() {
    use drivers::Camera;
    use hydra::sim::devices::SimRobot;
    use rayon::prelude::*;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    use std::time::{Duration, Instant};

    let cell = Arc::new(sim_cell("d435", 5));
    let q0 = hydra::sim::cell::random_configuration(&cell.robot, 0.15, &mut Rng::new(12));
    let robot = SimRobot::spawn(cell.clone(), &q0, 0.5, 1);
    let camera = robot.camera(5.0, 2);
    camera.next_frame().await.unwrap();
    let (busy, done) = (
        Arc::new(AtomicBool::new(false)),
        Arc::new(AtomicBool::new(false)),
    );
    let (b, d) = (busy.clone(), done.clone());
    // About 8 s of work on the shared pool, in 4 ms pieces; it ends early once told.
    let job = std::thread::spawn(move || {
        (0..2000 * rayon::current_num_threads())
            .into_par_iter()
            .for_each(|_| {
                b.store(true, Ordering::SeqCst);
                let t = Instant::now();
                while !d.load(Ordering::SeqCst) && t.elapsed() < Duration::from_millis(4) {
                    std::hint::spin_loop();
                }
            })
    });
    while !busy.load(Ordering::SeqCst) {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let mut waits = Vec::new();
    for _ in 0..3 {
        let t = Instant::now();
        let f = camera.next_frame().await.unwrap();
        waits.push(t.elapsed().as_secs_f64());
        assert_eq!((f.depth.width, f.depth.height), (1280, 720));
    }
    let held = job.is_finished();
    done.store(true, Ordering::SeqCst);
    job.join().unwrap();
    eprintln!("frames while the shared pool was busy after {waits:.2?} s");
    assert!(waits.iter().all(|&w| w < 3.0), "{waits:?} s");
    assert!(
        !held,
        "the job ended before the frames were taken: nothing was measured"
    );
}

/// The nearest-point pairing places the simulated D435's camera forward along its optical
/// axis (the depth noise on curved links: every seed); pairing along the pixels' rays does
/// not. The camera position's error is taken in the true camera frame, seeds 0-2.
#[test]
fn pairing_along_the_ray_removes_the_optical_axis_bias() {
    let mut cfg = sim_config();
    let forward = |cfg: &hydra::config::Config, seed| {
        let out = hydra::sim::job::run_sim(
            &cfg.robot,
            &cfg.sim,
            &hydra::commands::pipeline(cfg),
            cfg.sim.camera,
            None,
            seed,
        )
        .unwrap();
        let error = out.truth.inverse() * iso(&out.result);
        (error.translation.vector.z * 1e3, out.translation_error_mm)
    };
    let mut rows = Vec::new();
    for seed in 0..3 {
        cfg.registration.association = hydra::register::Association::Nearest;
        let nearest = forward(&cfg, seed);
        cfg.registration.association = hydra::register::Association::Ray;
        let ray = forward(&cfg, seed);
        rows.push((nearest, ray));
    }
    eprintln!("(along the axis, error) mm per seed, nearest and ray: {rows:?}");
    // Measured (mm along the optical axis, error): nearest +0.49 / 0.68, +0.37 / 0.41,
    // +0.23 / 0.27; ray -0.11 / 0.45, -0.10 / 0.22, -0.11 / 0.12.
    for (seed, ((near_z, near), (ray_z, ray))) in rows.iter().enumerate() {
        assert!(
            *near_z > 0.15,
            "seed {seed}: nearest {near_z:.3} mm along the axis"
        );
        assert!(
            ray_z.abs() < 0.2,
            "seed {seed}: ray {ray_z:.3} mm along the axis"
        );
        assert!(
            ray < near,
            "seed {seed}: ray {ray:.3} mm, nearest {near:.3} mm"
        );
    }
}
