//! `cargo bench --bench offline`: time per stage of `hydra offline` on the bundled xArm
//! recording, and the registration alone on 3, 6, 9 and 10 configurations. Prints a table of
//! medians over repeated runs (release profile).

use std::path::Path;
use std::time::Instant;

use hydra::config::Config;
use hydra::offline::{
    build_configs, load_robot, read_recording, recording_path, run, select, OfflineOptions,
};
use hydra::register::{register, ConfigData};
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

    row(
        "load robot (URDF, meshes, 20k samples)",
        time(reps, || load_robot(&cfg, 0).unwrap()),
    );
    let model = load_robot(&cfg, 0).unwrap();
    let path = recording_path(&cfg, None).unwrap();
    row(
        "read recording (MCAP, CDR, dwells)",
        time(reps, || read_recording(&cfg, &path, &model.robot).unwrap()),
    );
    let rec = read_recording(&cfg, &path, &model.robot).unwrap();
    let caps = select(&rec, None).unwrap();
    row(
        "observe + pose model (10 configurations)",
        time(reps, || {
            build_configs(&cfg, &model, &caps, "bench", 0).unwrap()
        }),
    );
    let configs = build_configs(&cfg, &model, &caps, "bench", 0).unwrap();
    let params = cfg.registration.clone();
    for n in [3usize, 6, 9, 10] {
        let refs: Vec<&ConfigData> = configs.iter().take(n).collect();
        let pts: usize = refs.iter().map(|c| c.observed.len()).sum();
        row(
            &format!("solve, {n} configurations ({pts} points)"),
            time(reps, || {
                register(&refs, &params, &mut Rng::stream(0, 2)).unwrap()
            }),
        );
    }
    row(
        "whole hydra offline (10 configurations)",
        time(reps.min(5), || {
            run(&cfg, &OfflineOptions::default()).unwrap()
        }),
    );
}
