// scratch: overlay projected model on image for one configuration
use hydra::config::Config;
use hydra::observe::*;
use hydra::offline::*;
use hydra::register::*;
use hydra::rng::Rng;
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let ci: usize = args[1].parse().unwrap();
    let cfg = Config::load(Path::new("config/xarm7_realsense.toml")).unwrap();
    let model = load_robot(&cfg, 0).unwrap();
    let path = recording_path(&cfg, None).unwrap();
    let mut cfg2 = cfg.clone();
    cfg2.camera.mask = cfg.camera.mask.clone();
    let bag = drivers::bag::Bag::open(&path).unwrap();
    let topics = drivers::RecordingTopics {
        joint_states: cfg.camera.joint_states.clone(),
        depth: cfg.camera.depth.clone(),
        camera_info: cfg.camera.camera_info.clone(),
        color: cfg.camera.color.clone(),
        mask: cfg.camera.mask.clone(),
    };
    let rec = drivers::Recording::from_bag(&bag, &topics, &cfg.dwell.params()).unwrap();
    let caps = select(&rec, None).unwrap();
    let configs = build_configs(&cfg, &model, &caps, "x", 0).unwrap();
    let refs: Vec<&ConfigData> = configs.iter().collect();
    let reg = register(&refs, &cfg.registration.params(), &mut Rng::stream(0, 2)).unwrap();
    let c = caps[ci];
    let color = c.color.as_ref().unwrap().decode("c").unwrap();
    let mask = mask_from_image(&c.mask.as_ref().unwrap().decode("m").unwrap(), "m").unwrap();
    let depth = depth_from_image(&c.depth, "d").unwrap();
    let k = Intrinsics::from_camera_info(&c.camera_info, "k").unwrap();
    let (w, h) = (color.width as usize, color.height as usize);
    let mut img = color.data.clone();
    let band = hydra::observe::band::boundary_band(&mask, 3, 10);
    // darken, mark band blue
    for i in 0..w * h {
        for ch in 0..3 {
            img[i * 3 + ch] /= 2;
        }
        if band.data[i] {
            img[i * 3 + 2] = 255;
        }
    }
    let q = model
        .robot
        .joint_values(&c.joints.name, &c.joints.position, "j")
        .unwrap();
    let (pts, _) = model.posed(&q);
    let inv = reg.transform.inverse();
    // z-buffer of model points
    let mut zb = vec![f64::INFINITY; w * h];
    for p in &pts {
        let pc = inv * p;
        let (u, v) = k.project(pc.x, pc.y, pc.z);
        let (u, v) = (u.round() as i64, v.round() as i64);
        if u >= 0 && v >= 0 && (u as usize) < w && (v as usize) < h {
            let i = v as usize * w + u as usize;
            if pc.z < zb[i] {
                zb[i] = pc.z;
            }
        }
    }
    let mut diffs = vec![];
    for i in 0..w * h {
        if zb[i].is_finite() {
            img[i * 3 + 1] = 255;
            let dz = depth.z[i] as f64 - zb[i];
            if dz.is_finite() && mask.data[i] {
                diffs.push(dz);
            }
        }
    }
    diffs.sort_by(|a, b| a.total_cmp(b));
    let n = diffs.len();
    if n > 0 {
        println!("config {ci}: model-vs-depth dz (inside mask, visible model pts): n={n} p10 {:.1} med {:.1} p90 {:.1} mm", diffs[n/10]*1e3, diffs[n/2]*1e3, diffs[9*n/10]*1e3);
    }
    image::save_buffer(
        format!("/tmp/overlay_{ci}.png"),
        &img,
        w as u32,
        h as u32,
        image::ColorType::Rgb8,
    )
    .unwrap();
}
