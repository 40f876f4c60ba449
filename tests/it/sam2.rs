//! SAM 2 over ONNX Runtime, verified by numbers on stand-in models with the real exports'
//! signatures (tests/models/make_sam2_test_models.py: block-mean encoder, disc decoder).

use super::util::*;
use drivers::msg::Image;
use hydra::pipeline::read_recording;
use hydra::segment::sam2::prompts::{from_mask, from_projection, AutoPrompt};
use hydra::segment::sam2::{Fit, Prompt, Rgb, Sam2, Sam2Config};

fn models() -> PathBuf {
    root().join("tests/models")
}

fn sam_config(decoder: &str, fit: &str) -> Sam2Config {
    Sam2Config {
        encoder: Some(models().join("sam2_standin.encoder.onnx")),
        decoder: Some(models().join(decoder)),
        fit: match fit {
            "pad" => Fit::Pad,
            _ => Fit::Stretch,
        },
        ..Default::default()
    }
}

fn load(decoder: &str, fit: &str) -> Sam2 {
    Sam2::load(&sam_config(decoder, fit)).unwrap()
}

/// Left half red, right half blue.
fn halves(w: usize, h: usize) -> Rgb {
    let mut data = Vec::with_capacity(w * h * 3);
    for _ in 0..h {
        for x in 0..w {
            data.extend_from_slice(if x < w / 2 {
                &[255, 0, 0]
            } else {
                &[0, 0, 255]
            });
        }
    }
    Rgb {
        width: w,
        height: h,
        data,
    }
}

const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const STD: [f32; 3] = [0.229, 0.224, 0.225];

fn norm(v: f32, c: usize) -> f32 {
    (v / 255.0 - MEAN[c]) / STD[c]
}

#[test]
fn encoder_input_is_resized_and_normalised_as_sam2_expects() {
    let img = halves(640, 480);
    // Stretch: the image fills the 1024 square; 16x16 block means of the input away from the
    // colour edge are the normalised colours exactly.
    let mut sam = load("sam2_standin.decoder.onnx", "stretch");
    assert_eq!(sam.input_size(), 1024);
    let e = sam.embed(&img).unwrap();
    let (shape, v) = e.get("image_embed").unwrap();
    assert_eq!(shape, &[1, 3, 64, 64]);
    let at = |c: usize, y: usize, x: usize| v[c * 4096 + y * 64 + x];
    for y in [0, 20, 63] {
        for x in [0, 10, 30] {
            assert!((at(0, y, x) - norm(255.0, 0)).abs() < 1e-4);
            assert!((at(2, y, x) - norm(0.0, 2)).abs() < 1e-4);
        }
        for x in [33, 50, 63] {
            assert!((at(0, y, x) - norm(0.0, 0)).abs() < 1e-4);
            assert!((at(2, y, x) - norm(255.0, 2)).abs() < 1e-4);
        }
    }
    // The 4x4 means (high_res_feats_0) agree with the 16x16 ones where both are uniform.
    let (s0, f0) = e.get("high_res_feats_0").unwrap();
    assert_eq!(s0, &[1, 3, 256, 256]);
    assert!((f0[100 * 256 + 10] - norm(255.0, 0)).abs() < 1e-4);
    // Pad: long side to 1024, the image covers rows 0..768; below it the input is zero.
    let mut sam = load("sam2_standin.decoder.onnx", "pad");
    let e = sam.embed(&img).unwrap();
    let (_, v) = e.get("image_embed").unwrap();
    let at = |c: usize, y: usize, x: usize| v[c * 4096 + y * 64 + x];
    assert!((at(1, 10, 5) - norm(0.0, 1)).abs() < 1e-4);
    assert!((at(0, 46, 5) - norm(255.0, 0)).abs() < 1e-4);
    for c in 0..3 {
        assert_eq!(at(c, 48, 5), 0.0);
        assert_eq!(at(c, 63, 60), 0.0);
    }
}

/// IoU of a mask with the ellipse of semi-axes (a, b) about (cx, cy), in pixels.
fn ellipse_iou(m: &hydra::segment::sam2::Sam2Mask, cx: f64, cy: f64, a: f64, b: f64) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for y in 0..m.height {
        for x in 0..m.width {
            let e = ((x as f64 - cx) / a).powi(2) + ((y as f64 - cy) / b).powi(2) <= 1.0;
            let s = m.data[y * m.width + x];
            inter += (e && s) as usize;
            union += (e || s) as usize;
        }
    }
    inter as f64 / union.max(1) as f64
}

#[test]
fn prompts_masks_and_the_best_mask_by_predicted_iou() {
    let img = halves(640, 480);
    let prompt = Prompt {
        // The positives' mean is (320, 240); the box and the negative must not move it.
        positive: vec![(300.0, 230.0), (340.0, 250.0)],
        negative: vec![(10.0, 10.0)],
        bbox: Some([100.0, 100.0, 500.0, 400.0]),
    };
    for (decoder, fit, a, b) in [
        (
            "sam2_standin.decoder.onnx",
            "stretch",
            120.0 / 1.6,
            120.0 / (1024.0 / 480.0),
        ),
        ("sam2_standin.decoder.onnx", "pad", 75.0, 75.0),
        (
            "sam2_standin_orig.decoder.onnx",
            "stretch",
            120.0 / 1.6,
            120.0 / (1024.0 / 480.0),
        ),
    ] {
        let mut sam = load(decoder, fit);
        let e = sam.embed(&img).unwrap();
        let m = sam.segment(&e, &prompt).unwrap();
        assert_eq!((m.width, m.height), (640, 480));
        assert_eq!(
            m.index, 1,
            "{decoder} {fit}: the mask with IoU 0.9 is the best"
        );
        assert!((m.iou - 0.9).abs() < 1e-6);
        let iou = ellipse_iou(&m, 320.0, 240.0, a, b);
        assert!(
            iou > 0.97,
            "{decoder} {fit}: IoU {iou:.3} with the expected ellipse"
        );
    }
}

#[test]
fn broken_sam2_inputs_are_errors_naming_the_problem() {
    let load_err = |c: Sam2Config| match Sam2::load(&c) {
        Ok(_) => panic!("loaded"),
        Err(e) => e.to_string(),
    };
    let mut c = sam_config("sam2_standin.decoder.onnx", "stretch");
    c.encoder = Some(models().join("missing.onnx"));
    assert!(load_err(c).contains("missing.onnx"));
    // Encoder and decoder swapped.
    let mut c = sam_config("sam2_standin.decoder.onnx", "stretch");
    std::mem::swap(&mut c.encoder, &mut c.decoder);
    let e = load_err(c);
    assert!(e.contains("encoder") && e.contains("decoder"), "{e}");
    let mut c = sam_config("sam2_standin.encoder.onnx", "stretch");
    c.decoder = Some(models().join("sam2_standin.encoder.onnx"));
    assert!(load_err(c).contains("decoder"));
    // Not ONNX at all.
    let d = tmp("sam2-garbage");
    std::fs::write(d.join("bad.onnx"), b"this is not a protobuf").unwrap();
    let mut c = sam_config("sam2_standin.decoder.onnx", "stretch");
    c.decoder = Some(d.join("bad.onnx"));
    assert!(load_err(c).contains("bad.onnx"));
    let p = edited_config("sam2-fit", |t| {
        format!("{t}\n[segment.sam2]\nfit = \"crop\"\n")
    });
    let e = Config::load(&p).unwrap_err().to_string();
    assert!(e.contains("crop") && e.contains("fit"), "{e}");
    // An empty prompt and a colour image that is not colour.
    let mut sam = load("sam2_standin.decoder.onnx", "stretch");
    let e = sam.embed(&halves(64, 48)).unwrap();
    assert!(sam
        .segment(&e, &Prompt::default())
        .unwrap_err()
        .to_string()
        .contains("empty prompt"));
    let mono = Image {
        width: 4,
        height: 4,
        encoding: "mono16".into(),
        step: 8,
        data: vec![0; 32],
        ..Default::default()
    };
    assert!(Rgb::from_image(&mono, "colour")
        .unwrap_err()
        .to_string()
        .contains("mono16"));
}

#[test]
fn a_missing_onnxruntime_library_is_an_error_naming_it() {
    // ONNX Runtime is loaded once per process, so this runs in a process of its own.
    let d = tmp("sam2-nolib");
    let cfg = edited_config("sam2-nolib", |t| {
        format!(
            "{t}\n[segment]\nmethod = \"sam2\"\n[segment.sam2]\nencoder = \"{}\"\ndecoder = \"{}\"\nonnxruntime = \"{}\"\n",
            models().join("sam2_standin.encoder.onnx").display(),
            models().join("sam2_standin.decoder.onnx").display(),
            d.join("libonnxruntime.so.9").display()
        )
    });
    let (ok, _, err) = hydra_cli(&["offline", "--config", cfg.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("libonnxruntime.so.9"), "{err}");
}

#[test]
fn sam2_pipeline_on_the_real_recording_without_its_mask_topic() {
    // The whole path on real data: colour decoded from the bag, prompts from the motion
    // masks, then from the robot projected at the estimate. The stand-in decoder draws a
    // disc of 120 model pixels about the positives' mean, so each mask must be that disc.
    let mut cfg = config();
    cfg.segment.method = hydra::segment::SegmentMethod::Sam2;
    cfg.segment.sam2 = sam_config("sam2_standin.decoder.onnx", "stretch");
    cfg.segment.model_rounds = 1;
    let model = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let s = hydra::commands::pipeline(&cfg);
    let rec = read_recording(&s, cfg.recording.path.as_ref().unwrap(), &model.robot).unwrap();
    assert!(rec
        .captures
        .iter()
        .all(|c| c.mask.is_none() && c.color.is_some()));
    let all: Vec<&drivers::Capture> = rec.captures.iter().collect();
    let frames = hydra::pipeline::decode_all(&all, &rec.source).unwrap();
    let selected = [0, 1, 2, 3];
    let inputs = hydra::pipeline::Inputs {
        source: &rec.source,
        captures: &all,
        frames: &frames,
        selected: &selected,
    };
    let joints = hydra::pipeline::joint_values(&model, &all[..4], "j", "bag").unwrap();
    let out = hydra::pipeline::masks::masks(&s, &model, &inputs, &joints, 0).unwrap();
    assert_eq!(out.len(), 4);
    for m in &out {
        let (w, h) = (m.width as f64, m.height as f64);
        let expected = std::f64::consts::PI * (120.0 * w / 1024.0) * (120.0 * h / 1024.0);
        let area = m.count() as f64;
        // Discs cut by the image border are smaller; none should be larger.
        assert!(
            area <= expected * 1.05 && area > 0.3 * expected,
            "{area} vs {expected}"
        );
    }
}

#[test]
fn automatic_prompts_land_on_the_robot_in_the_simulated_cell() {
    let cell = sim_cell("d435", 5);
    let model = hydra::pipeline::load_robot(&sim_config().robot).unwrap();
    let mut rng = Rng::new(3);
    let mut checked = 0;
    while checked < 3 {
        let q = hydra::sim::cell::random_configuration(&cell.robot, 0.15, &mut rng);
        let frame = cell.render(&q);
        let robot = hydra::observe::Mask {
            width: frame.width,
            height: frame.height,
            data: frame
                .object
                .iter()
                .map(|&o| o == hydra::sim::scene::ROBOT)
                .collect(),
        };
        if robot.count() < 5000 {
            continue;
        }
        checked += 1;
        let k = cell.camera.clone();
        let ids = hydra::segment::model_masks::link_ids(
            &model.robot,
            &model.meshes,
            &q,
            &cell.t_base_camera,
            &k,
            frame.width,
            frame.height,
        );
        let on = |&(x, y): &(f64, f64)| robot.data[y as usize * robot.width + x as usize];
        let p = from_projection(frame.width, frame.height, &ids, &AutoPrompt::default()).unwrap();
        assert!(!p.positive.is_empty());
        assert!(
            p.positive.iter().all(on),
            "a projected positive is off the robot"
        );
        assert!(
            p.negative.iter().all(|n| !on(n)),
            "a negative is on the robot"
        );
        let b = p.bbox.unwrap();
        for (i, _) in robot.data.iter().enumerate().filter(|(_, &v)| v) {
            let (x, y) = ((i % robot.width) as f64, (i / robot.width) as f64);
            assert!(x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3]);
        }
        // From a rough mask (the exact one eroded and with a bite taken out) the positives
        // still land on the robot.
        let rough = hydra::observe::band::erode(&robot, 5);
        let p = from_mask(&rough, &AutoPrompt::default()).unwrap();
        let hits = p.positive.iter().filter(|x| on(x)).count();
        assert!(hits as f64 >= 0.95 * p.positive.len() as f64);
    }
}
