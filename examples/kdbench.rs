use hydra::register::kdtree::KdTree;
use hydra::rng::Rng;
use nalgebra::Point3;
use std::time::Instant;
fn main() {
    let cfg =
        hydra::config::Config::load(std::path::Path::new("config/xarm7_realsense.toml")).unwrap();
    let model = hydra::offline::load_robot(&cfg, 0).unwrap();
    let q = vec![0.0; model.robot.joints.len()];
    let (pts, _) = model.posed(&q);
    let t = Instant::now();
    let tree = KdTree::new(&pts);
    println!("build {:?}", t.elapsed());
    let mut r = Rng::new(1);
    let qs: Vec<Point3<f64>> = (0..100000)
        .map(|_| {
            let p = pts[r.below(pts.len())];
            p + nalgebra::Vector3::new(r.normal(), r.normal(), r.normal()) * 0.005
        })
        .collect();
    let t = Instant::now();
    let mut s = 0usize;
    for q in &qs {
        if let Some((j, _)) = tree.nearest_within(q, 0.1) {
            s += j;
        }
    }
    println!(
        "query {:.3} us {}",
        t.elapsed().as_secs_f64() * 1e6 / qs.len() as f64,
        s
    );
}
