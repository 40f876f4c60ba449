fn main() {
    let cfg = hydra::config::Config::load(std::path::Path::new(&std::env::args().nth(1).unwrap()))
        .unwrap();
    let cam = std::env::args().nth(2).unwrap_or("d435".into());
    let model = hydra::offline::load_robot(&cfg, 0).unwrap();
    let meshes = hydra::robot::link_meshes(&model.robot).unwrap();
    let mut rng = hydra::rng::Rng::new(3);
    let cell =
        hydra::sim::Cell::new(model.robot.clone(), meshes, &cfg.sim, &cam, &mut rng).unwrap();
    let t = std::time::Instant::now();
    let q = hydra::sim::cell::random_configuration(&model.robot, 0.15, &mut rng);
    let f = cell.render(&q);
    println!("render {:?}", t.elapsed());
    let c = cell.capture(&q, 0, drivers::msg::Time::default(), &mut rng);
    let Some(c) = c else {
        println!("not visible");
        return;
    };
    let col = match c.color.unwrap() {
        drivers::ImageData::Raw(i) => i,
        _ => panic!(),
    };
    drivers::image_data::write_png(std::path::Path::new("/tmp/sim_color.png"), &col).unwrap();
    let d = hydra::observe::depth_from_image(&c.depth, "d").unwrap();
    let img = drivers::msg::Image {
        width: d.width as u32,
        height: d.height as u32,
        encoding: "rgb8".into(),
        step: 3 * d.width as u32,
        data: d
            .z
            .iter()
            .flat_map(|z| {
                let v = if z.is_finite() {
                    ((z - 0.5) / 2.5 * 255.0).clamp(0.0, 255.0) as u8
                } else {
                    0
                };
                [v, v, if z.is_finite() { v } else { 255 }]
            })
            .collect(),
        ..Default::default()
    };
    drivers::image_data::write_png(std::path::Path::new("/tmp/sim_depth.png"), &img).unwrap();
    let _ = f;
}
