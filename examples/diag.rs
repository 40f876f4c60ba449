// scratch: for subsets, is the error a local minimum or the data?
use hydra::config::Config;
use hydra::offline::*;
use hydra::register::*;
use hydra::rng::Rng;
use std::path::Path;

fn main() {
    let cfg = Config::load(Path::new("config/xarm7_realsense.toml")).unwrap();
    let model = load_robot(&cfg, 0).unwrap();
    let path = recording_path(&cfg, None).unwrap();
    let rec = read_recording(&cfg, &path, &model.robot).unwrap();
    let caps = select(&rec, None).unwrap();
    let configs = build_configs(&cfg, &model, &caps, "x", 0).unwrap();
    let p = cfg.registration.params();
    let all: Vec<&ConfigData> = configs.iter().collect();
    let full = register(&all, &p, &mut Rng::stream(0, 2)).unwrap();
    for i in 0..configs.len() {
        let refs = vec![&configs[i]];
        let t = icp::refine(&refs, full.transform, &p);
        let dr = (t.rotation * full.transform.rotation.inverse()).scaled_axis();
        let dt = t.translation.vector - full.transform.translation.vector;
        println!(
            "single {i}: dt {:.1} {:.1} {:.1} mm  dr {:.2} {:.2} {:.2} deg",
            dt.x * 1e3,
            dt.y * 1e3,
            dt.z * 1e3,
            dr.x.to_degrees(),
            dr.y.to_degrees(),
            dr.z.to_degrees()
        );
    }
    for s in [[3usize, 5, 8], [1, 3, 5], [2, 3, 5], [4, 6, 9], [0, 1, 2]] {
        let refs: Vec<&ConfigData> = s.iter().map(|&i| &configs[i]).collect();
        let reg = register(&refs, &p, &mut Rng::stream(0, 2)).unwrap();
        let from_full = icp::refine(&refs, full.transform, &p);
        let d = |a: &nalgebra::Isometry3<f64>| {
            (a.translation.vector - full.transform.translation.vector).norm() * 1e3
        };
        println!("{s:?}: multistart {:.2} mm score {:.4e} | icp from full {:.2} mm score {:.4e} | full score {:.4e} | hyp {:?} chosen {}",
            d(&reg.transform), icp::score_all(&refs, &reg.transform, &p), d(&from_full), icp::score_all(&refs, &from_full, &p), icp::score_all(&refs, &full.transform, &p), reg.hypothesis_scores.iter().map(|x| format!("{:.3e}", x)).collect::<Vec<_>>(), reg.chosen_hypothesis);
    }
}
