//! `cargo bench --bench offline`: time per stage of `hydra offline` on the bundled xArm
//! recording, the registration alone on 3, 6, 9 and 10 configurations, segmentation (SAM 2
//! frame handling with the stand-in models, motion + model masks), CDR decoding of a depth
//! image and a frame's latency over loopback zenoh. Prints a table of medians over repeated
//! runs (release profile). SAM 2 rows need tests/setup-onnxruntime.sh to have run.

use std::path::Path;
use std::time::Instant;

use hydra::commands::offline::calibrate;
use hydra::commands::pipeline;
use hydra::config::Config;
use hydra::pipeline::{
    decode_all, joint_values, load_robot, masked_configurations, read_recording, recording_path,
    select, Inputs,
};
use hydra::register::{register, register_with, Configuration};
use hydra::rng::Rng;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, f64) {
    let mut v = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t = Instant::now();
        std::hint::black_box(f());
        v.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let min = v.iter().copied().fold(f64::INFINITY, f64::min);
    (median(v), min)
}

fn main() {
    let cfg_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/xarm7_realsense.toml");
    let cfg = Config::load(&cfg_path).expect("bundled config");
    let reps = std::env::var("HYDRA_BENCH_REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(15);
    println!(
        "hydra offline on the bundled xArm 7 recording, {} threads, {reps} repetitions",
        rayon::current_num_threads()
    );
    println!("{:<40} {:>12} {:>12}", "stage", "median ms", "min ms");
    let row = |name: &str, (med, min): (f64, f64)| println!("{name:<40} {med:>12.2} {min:>12.2}");

    let s = pipeline(&cfg);
    row(
        "load robot (URDF, meshes, 20k samples)",
        time(reps, || load_robot(&cfg.robot).unwrap()),
    );
    let model = load_robot(&cfg.robot).unwrap();
    let path = recording_path(&cfg.recording, None).unwrap();
    row(
        "read recording (MCAP, CDR, dwells)",
        time(reps, || read_recording(&s, &path, &model.robot).unwrap()),
    );
    let rec = read_recording(&s, &path, &model.robot).unwrap();
    let caps = select(&rec, None).unwrap();
    let observe = |caps: &[&drivers::Capture]| {
        masked_configurations(&model, caps, &cfg.observe, "joints", "bench", 0).unwrap()
    };
    row(
        "observe + pose model (10 configurations)",
        time(reps, || observe(&caps)),
    );
    let configs = observe(&caps);
    let params = cfg.registration.clone();
    // The extended model of issue 11: seven joint offsets (0.1 deg priors) and the depth scale.
    let extended = hydra::pipeline::model::ModelParams {
        joint_offset_prior_deg: 0.1,
        depth_scale_prior: 0.01,
        ..Default::default()
    }
    .priors(&model.robot)
    .unwrap();
    for n in [3usize, 6, 9, 10] {
        let refs: Vec<&Configuration> = configs.iter().take(n).collect();
        let pts: usize = refs.iter().map(|c| c.observed.len()).sum();
        row(
            &format!("solve, {n} configurations ({pts} points)"),
            time(reps, || {
                register(&refs, &params, &mut Rng::stream(0, 2)).unwrap()
            }),
        );
        row(
            "  the same, extended model (+8 parameters)",
            time(reps, || {
                register_with(&refs, &params, &extended, &mut Rng::stream(0, 2)).unwrap()
            }),
        );
    }
    // The nearest-neighbour search the ICP spends most of its time in: every observed point
    // of 9 configurations, at the solution, against its configuration's model (one thread).
    let refs: Vec<&Configuration> = configs.iter().take(9).collect();
    let at = register(&refs, &params, &mut Rng::stream(0, 2))
        .unwrap()
        .transform;
    let queries: Vec<_> = refs
        .iter()
        .map(|c| c.observed.iter().map(|o| at * o).collect::<Vec<_>>())
        .collect();
    let n: usize = queries.iter().map(Vec::len).sum();
    row(
        &format!("nearest neighbours, {n} points, 3 cm"),
        time(reps, || {
            refs.iter()
                .zip(&queries)
                .map(|(c, q)| {
                    q.iter()
                        .filter(|q| c.tree().nearest_within(q, 0.03).is_some())
                        .count()
                })
                .sum::<usize>()
        }),
    );
    row(
        "whole hydra offline (10 configurations)",
        time(reps.min(5), || calibrate(&cfg, None, None).unwrap()),
    );
    segmentation(&cfg, &model, reps);
    transport(&rec, reps);
    drift(reps);
}

/// The daemon's drift check on rendered D435 frames: its cost per frame, and over 20 random
/// cells its detection rate for 5 mm and 0.5 deg knocks and its false alarms for a still
/// camera and for a person standing between camera and robot (5 checks each, the daemon's
/// 3-of-5 rule).
fn drift(reps: usize) {
    use drivers::RgbdFrame;
    use hydra::daemon::monitor::Monitor;
    use hydra::daemon::Checker;
    use hydra::sim::cell::Cell;
    use nalgebra::{Isometry3, Vector3};
    let row = |name: &str, (med, min): (f64, f64)| println!("{name:<40} {med:>12.2} {min:>12.2}");
    let cfg_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/sim.toml");
    let cfg = Config::load(&cfg_path).expect("sim config");
    let model = load_robot(&cfg.robot).unwrap();
    let frame_of = |cell: &Cell, q: &[f64], rng: &mut Rng| -> RgbdFrame {
        let f = cell.render(q);
        let c = cell.measure(&f, q, 0, Default::default(), rng);
        RgbdFrame {
            stamp: c.stamp,
            frame_id: c.depth.header.frame_id.clone(),
            depth: c.depth,
            color: c.color,
            camera_info: c.camera_info,
        }
    };
    let mut counts = [0usize; 4];
    let trials = 20;
    let mut cost = Vec::new();
    let names = ["5 mm knock", "0.5 deg knock", "still", "person in view"];
    for t in 0..trials {
        let mut rng = Rng::new(100 + t as u64);
        let cell = Cell::new(
            model.robot.clone(),
            model.meshes.clone(),
            &cfg.sim,
            hydra::sim::sensor::CameraModel::D435,
            &mut rng,
        )
        .unwrap();
        let q = cell.seen_configuration(0.2, &mut rng).unwrap();
        let truth = cell.t_base_camera;
        let mut checker = Checker::new(150);
        checker
            .set_reference(&model, &frame_of(&cell, &q, &mut rng), &q, &truth)
            .unwrap();
        for (k, scenario) in names.iter().enumerate() {
            let mut c = cell.clone();
            match k {
                0 => c.t_base_camera = truth * Isometry3::translation(0.005, 0.0, 0.0),
                1 => {
                    c.t_base_camera = truth
                        * Isometry3::new(
                            Vector3::zeros(),
                            Vector3::new(0.0, 0.5f64.to_radians(), 0.0),
                        )
                }
                2 => {}
                _ => {
                    let eye = truth.translation.vector;
                    let side = eye.cross(&Vector3::z()).normalize() * 0.15;
                    let p = eye * 0.55 + side;
                    hydra::sim::scene::add_box(
                        &mut c.background,
                        &Isometry3::translation(p.x, p.y, 0.85),
                        &Vector3::new(0.35, 0.35, 1.7),
                        hydra::sim::scene::CLUTTER,
                    );
                }
            }
            let mut m = Monitor::new(5, 3, cfg.daemon.threshold_mm);
            m.background_threshold_mm = cfg.daemon.background_threshold_mm;
            for _ in 0..5 {
                let f = frame_of(&c, &q, &mut rng);
                let t0 = Instant::now();
                let (r, b) = checker.check(&model, &f, &q, &truth).unwrap();
                cost.push(t0.elapsed().as_secs_f64() * 1e3);
                m.update(Some(&r), b.as_ref());
            }
            if m.moved {
                counts[k] += 1;
            }
            let _ = scenario;
        }
    }
    let min = cost.iter().copied().fold(f64::INFINITY, f64::min);
    let _ = reps;
    row("drift check per 1280x720 frame", (median(cost), min));
    for (n, c) in names.iter().zip(counts) {
        println!(
            "{:<40} {:>12}",
            format!("  reported moved: {n}"),
            format!("{c}/{trials}")
        );
    }
}

fn segmentation(cfg: &Config, model: &hydra::robot::RobotModel, reps: usize) {
    use hydra::segment::sam2::{frame, prompts, Fit, Placement, Rgb, Sam2, Sam2Config};
    let row = |name: &str, (med, min): (f64, f64)| println!("{name:<40} {med:>12.2} {min:>12.2}");
    let img = Rgb {
        width: 1280,
        height: 720,
        data: (0..1280 * 720 * 3).map(|i| (i % 251) as u8).collect(),
    };
    let p = Placement::new(1280, 720, 1024, Fit::Stretch);
    row(
        "SAM 2 pre-process 1280x720 -> 1024",
        time(reps, || frame::preprocess(&img, &p)),
    );
    let logits: Vec<f32> = (0..256 * 256).map(|i| (i % 256) as f32 - 128.0).collect();
    row(
        "SAM 2 mask 256x256 -> 1280x720",
        time(reps, || frame::mask_from_low_res(&logits, 256, &p)),
    );
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/models");
    let sc = Sam2Config {
        encoder: Some(models.join("sam2_standin.encoder.onnx")),
        decoder: Some(models.join("sam2_standin.decoder.onnx")),
        ..Default::default()
    };
    match Sam2::load(&sc) {
        Ok(mut sam) => {
            row(
                "stand-in encoder incl. pre-process",
                time(reps, || sam.embed(&img).unwrap()),
            );
            let e = sam.embed(&img).unwrap();
            let pr = prompts::Prompt {
                positive: vec![(640.0, 360.0)],
                ..Default::default()
            };
            row(
                "stand-in decoder incl. mask",
                time(reps, || sam.segment(&e, &pr).unwrap()),
            );
        }
        Err(e) => println!("SAM 2 rows skipped: {e}"),
    }
    let mut c = cfg.clone();
    c.segment.method = hydra::segment::SegmentMethod::Motion;
    let s = pipeline(&c);
    let path = recording_path(&c.recording, None).unwrap();
    let rec = read_recording(&s, &path, &model.robot).unwrap();
    let caps = select(&rec, None).unwrap();
    let n = caps.len() as f64;
    let joints = joint_values(model, &caps, "joints", "bench").unwrap();
    let selected: Vec<usize> = (0..caps.len()).collect();
    let (med, min) = time(reps.min(3), || {
        // Decoding included, as the pipeline does it once per capture.
        let frames = decode_all(&caps, &rec.source).unwrap();
        let inputs = Inputs {
            source: &rec.source,
            captures: &caps,
            frames: &frames,
            selected: &selected,
        };
        hydra::pipeline::masks::masks(&s, model, &inputs, &joints, 0).unwrap()
    });
    row(
        &format!("motion + model masks, per frame ({n} frames)"),
        (med / n, min / n),
    );
}

fn transport(rec: &drivers::Recording, reps: usize) {
    use drivers::msg::{Image, RosMessage};
    use drivers::ros_zenoh::{Node, ZenohSettings};
    let row = |name: &str, (med, min): (f64, f64)| println!("{name:<40} {med:>12.2} {min:>12.2}");
    let depth = &rec.captures[0].depth;
    let bytes = depth.encode();
    let (med, min) = time(reps * 10, || Image::decode(&bytes).unwrap());
    row(
        &format!(
            "CDR decode {}x{} depth ({:.1} MB)",
            depth.width,
            depth.height,
            bytes.len() as f64 / 1e6
        ),
        (med, min),
    );
    println!(
        "{:<40} {:>12.0}",
        "  = MB/s (median)",
        bytes.len() as f64 / 1e6 / (med * 1e-3)
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let a = Node::open(&ZenohSettings::loopback(port, true), "bench_a")
            .await
            .unwrap();
        let b = Node::open(&ZenohSettings::loopback(port, false), "bench_b")
            .await
            .unwrap();
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let _sub = b
            .subscribe::<Image>("/bench/depth", move |m| {
                let _ = tx.send((std::time::Instant::now(), m.data.len()));
            })
            .await
            .unwrap();
        let publisher = a.publisher::<Image>("/bench/depth").await.unwrap();
        tokio::time::sleep(std::time::Duration::from_millis(500)).await;
        let mut lat = Vec::new();
        for _ in 0..reps.max(10) {
            let t = std::time::Instant::now();
            publisher.put(depth).await.unwrap();
            let (arrived, _) = rx.recv().await.unwrap();
            lat.push((arrived - t).as_secs_f64() * 1e3);
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
        let min = lat.iter().copied().fold(f64::INFINITY, f64::min);
        row(
            "depth frame over loopback zenoh (put->decoded)",
            (median(lat), min),
        );
    });
}
