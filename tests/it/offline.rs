//! The bundled real recording (xArm 7 + RealSense D435): the result against the authors',
//! determinism, subsets, the roboreg folder layout, and segmentation without the mask topic.

use super::util::*;
use drivers::npy::{Npy, NpyData};
use hydra::observe::{depth_from_image, mask_from_image};
use hydra::pipeline::read_recording;
use hydra::sim::sensor::CameraModel;

#[test]
fn all_ten_configurations_agree_with_the_authors_result() {
    let r = run(&config(), &OfflineOptions::default()).unwrap();
    let (dt, dr) = difference(&iso(&r), &reference());
    assert!(
        dt < 10.0 && dr < 1.0,
        "{dt:.2} mm, {dr:.3} deg from the reference"
    );
    assert_eq!(r.parent_frame, "link_base");
    assert_eq!(r.child_frame, "camera_color_optical_frame");
    assert_eq!(r.configurations_used, (0..10).collect::<Vec<_>>());
    assert_eq!(r.metrics.configurations, 10);
    assert!(
        r.metrics.inlier_fraction > 0.8,
        "{}",
        r.metrics.inlier_fraction
    );
    assert!(r.metrics.residual_rms_m > 0.0 && r.metrics.residual_rms_m < 0.01);
    assert!(r
        .stddev_mm
        .iter()
        .chain(&r.stddev_deg)
        .all(|s| s.is_finite() && *s > 0.0));
    // T_parent_child and translation/quaternion describe the same transform.
    let t = iso(&r).to_homogeneous();
    for (i, row) in r.t_parent_child.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            assert!((t[(i, j)] - v).abs() < 1e-9);
        }
    }
}

#[test]
fn two_runs_are_bit_identical() {
    let cfg = config();
    let opts = OfflineOptions {
        configurations: Some(vec![1, 4, 7, 8]),
        ..Default::default()
    };
    let a = without_timings(run(&cfg, &opts).unwrap());
    let b = without_timings(run(&cfg, &opts).unwrap());
    assert_eq!(a, b);
    let c = without_timings(
        run(
            &cfg,
            &OfflineOptions {
                seed: Some(1),
                ..opts
            },
        )
        .unwrap(),
    );
    assert_ne!(a, c, "the seed must matter");
}

#[test]
fn configuration_subsets_stay_near_the_full_estimate() {
    // Sanity bound only; the cross-validation figures are in `hydra crossval`.
    let cfg = config();
    let full = iso(&run(&cfg, &OfflineOptions::default()).unwrap());
    for sel in [vec![0, 4, 8], vec![1, 5, 9], vec![2, 3, 6, 7]] {
        let r = run(
            &cfg,
            &OfflineOptions {
                configurations: Some(sel.clone()),
                ..Default::default()
            },
        )
        .unwrap();
        let (dt, dr) = difference(&iso(&r), &full);
        assert!(dt < 40.0 && dr < 2.0, "{sel:?}: {dt:.1} mm {dr:.2} deg");
        assert_eq!(r.configurations_used, sel);
    }
}

// ---------------------------------------------------------------- recording formats

#[test]
fn roboreg_folder_holds_the_same_samples_as_the_bag() {
    let cfg = config();
    let robot = Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages()).unwrap();
    let s = hydra::commands::pipeline(&cfg);
    let bag = read_recording(&s, cfg.recording.path.as_ref().unwrap(), &robot).unwrap();
    assert_eq!(bag.captures.len(), 10);
    let folder = read_recording(&s, &fixtures().join("xarm7_realsense_folder"), &robot).unwrap();
    assert_eq!(folder.captures.len(), 2); // samples 0 and 5 are bundled
    for (f, n) in folder.captures.iter().zip([0usize, 5]) {
        let b = &bag.captures[n];
        let qf = robot
            .joint_values(&f.joints.name, &f.joints.position, "folder")
            .unwrap();
        let qb = robot
            .joint_values(&b.joints.name, &b.joints.position, "bag")
            .unwrap();
        for (x, y) in qf.iter().zip(&qb) {
            assert!((x - y).abs() < 1e-6, "sample {n}: joint {x} vs {y}");
        }
        let df = depth_from_image(&f.depth, "f").unwrap();
        let db = depth_from_image(&b.depth, "b").unwrap();
        let mut both = 0;
        for (a, c) in df.z.iter().zip(&db.z) {
            if a.is_finite() && c.is_finite() {
                both += 1;
                assert!((a - c).abs() < 0.0006, "depth {a} vs {c}");
            }
        }
        assert!(both > 100_000);
        let mf = mask_from_image(&f.mask.as_ref().unwrap().decode("f").unwrap(), "f").unwrap();
        let mb = mask_from_image(&b.mask.as_ref().unwrap().decode("b").unwrap(), "b").unwrap();
        assert_eq!(mf, mb);
        assert_eq!(f.camera_info.k, b.camera_info.k);
    }
}

/// Writes captures of the bag as a roboreg folder.
fn write_folder(dir: &Path, picks: &[usize]) {
    let cfg = config();
    let robot = Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages()).unwrap();
    let rec = read_recording(
        &hydra::commands::pipeline(&cfg),
        cfg.recording.path.as_ref().unwrap(),
        &robot,
    )
    .unwrap();
    std::fs::copy(
        fixtures().join("xarm7_realsense_folder/camera_info.yaml"),
        dir.join("camera_info.yaml"),
    )
    .unwrap();
    for (k, &i) in picks.iter().enumerate() {
        let c = &rec.captures[i];
        let d = depth_from_image(&c.depth, "d").unwrap();
        let z: Vec<f32> =
            d.z.iter()
                .map(|v| if v.is_finite() { *v } else { 0.0 })
                .collect();
        let npy = Npy {
            shape: vec![d.height, d.width],
            data: NpyData::F32(z),
        };
        std::fs::write(dir.join(format!("depth_{k}.npy")), npy.to_bytes()).unwrap();
        let q = robot
            .joint_values(&c.joints.name, &c.joints.position, "j")
            .unwrap();
        let chain = robot.actuated_values(&q);
        std::fs::write(
            dir.join(format!("joint_state_{k}.npy")),
            Npy {
                shape: vec![chain.len()],
                data: NpyData::F64(chain),
            }
            .to_bytes(),
        )
        .unwrap();
        let m = c.mask.as_ref().unwrap().decode("m").unwrap();
        image::save_buffer(
            dir.join(format!("mask_sam2_img_{k}.png")),
            &m.data,
            m.width,
            m.height,
            image::ExtendedColorType::L8,
        )
        .unwrap();
    }
}

#[test]
fn roboreg_folder_calibrates_like_the_bag() {
    let dir = tmp("folder");
    write_folder(&dir, &[0, 3, 6, 9]);
    // All points, so that both read the same points (sub-samples are seeded per configuration
    // number, and the folder numbers its samples 0..3).
    let mut cfg = config();
    cfg.observe.max_points = 0;
    let from_folder = run(
        &cfg,
        &OfflineOptions {
            recording: Some(dir.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    let from_bag = run(
        &cfg,
        &OfflineOptions {
            configurations: Some(vec![0, 3, 6, 9]),
            ..Default::default()
        },
    )
    .unwrap();
    let (dt, dr) = difference(&iso(&from_folder), &iso(&from_bag));
    assert!(dt < 1e-6 && dr < 1e-6, "{dt} mm {dr} deg");
    assert_eq!(from_folder.child_frame, "camera_color_optical_frame");
}

#[test]
fn motion_then_model_segmentation_on_the_simulated_cell() {
    // The cell without its masks: motion across the session, a first estimate, then
    // model-guided masks; compared with the exact masks and the truth.
    let mut cfg = sim_config();
    cfg.sim.configurations = 8;
    cfg.segment.method = hydra::segment::SegmentMethod::Motion;
    let robot = Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages()).unwrap();
    let meshes = hydra::robot::link_meshes(&robot).unwrap();
    let mut rng = Rng::new(21);
    let cell = hydra::sim::Cell::new(robot, meshes, &cfg.sim, CameraModel::D435, &mut rng).unwrap();
    let (rec, _) = cell.session(8, 1.7e9, &mut rng).unwrap();
    let truth_masks: Vec<hydra::observe::Mask> = rec
        .captures
        .iter()
        .map(|c| mask_from_image(&c.mask.as_ref().unwrap().decode("m").unwrap(), "m").unwrap())
        .collect();
    let mut unmasked = rec.clone();
    unmasked.captures.iter_mut().for_each(|c| c.mask = None);
    let model = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let s = hydra::commands::pipeline(&cfg);
    let caps: Vec<&drivers::Capture> = unmasked.captures.iter().collect();
    let frames = hydra::pipeline::decode_all(&caps, &unmasked.source).unwrap();
    let selected: Vec<usize> = (0..caps.len()).collect();
    let inputs = hydra::pipeline::Inputs {
        source: &unmasked.source,
        captures: &caps,
        frames: &frames,
        selected: &selected,
    };
    let joints = hydra::pipeline::joint_values(&model, &caps, "j", "sim").unwrap();
    let segmented = hydra::pipeline::masks::masks(&s, &model, &inputs, &joints, 0).unwrap();
    for ((m, t), c) in segmented.iter().zip(&truth_masks).zip(&caps) {
        let iou = hydra::segment::motion::iou(m, t);
        assert!(iou >= 0.9, "configuration {}: IoU {iou:.3}", c.index);
    }
    let r = hydra::pipeline::calibrate_recording(
        &s,
        &model,
        &unmasked,
        None,
        0,
        hydra::pipeline::Stages::new(),
    )
    .unwrap();
    let (dt, dr) = difference(&iso(&r), &cell.t_base_camera);
    assert!(dt < 2.0 && dr < 0.1, "{dt} mm {dr} deg");
}

#[test]
fn motion_segmentation_on_the_real_recording_agrees_with_sam2_masks() {
    let with_masks = run(&config(), &OfflineOptions::default()).unwrap();
    let mut cfg = config();
    cfg.segment.method = hydra::segment::SegmentMethod::Motion;
    let without = run(&cfg, &OfflineOptions::default()).unwrap();
    let (dt, dr) = difference(&iso(&without), &iso(&with_masks));
    assert!(
        dt < 10.0 && dr < 1.0,
        "{dt:.2} mm {dr:.3} deg from the SAM 2 calibration"
    );
    assert!(without.stage_seconds.iter().any(|(s, _)| s == "segment"));
}

#[test]
fn motion_segmentation_of_short_real_sessions_finds_the_robot_in_every_configuration() {
    // Sessions of five configurations of the real recording, each alone (its background from
    // its own five frames, as a five-configuration session has it): every configuration's
    // motion mask holds part of the robot as the recording's SAM 2 masks have it (not all of
    // each mask is: a second arm behind the xArm moves too), and each session calibrates from
    // motion masks alone to a result whose reported stddev covers its distance from the
    // full-set calibration.
    let cfg = config();
    let model = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    // Read with the masks (the recording's own), segmented without them.
    let s = hydra::commands::pipeline(&cfg);
    let rec = read_recording(&s, cfg.recording.path.as_ref().unwrap(), &model.robot).unwrap();
    let full = iso(&run(&cfg, &OfflineOptions::default()).unwrap());
    let seg = hydra::segment::SegmentConfig {
        method: hydra::segment::SegmentMethod::Motion,
        ..cfg.segment.clone()
    };
    let mut motion = hydra::commands::pipeline(&cfg);
    motion.segment = &seg;
    for session in [
        [0, 1, 2, 3, 4],
        [5, 6, 7, 8, 9],
        [0, 2, 4, 6, 8],
        [1, 3, 5, 7, 9],
    ] {
        let caps: Vec<&drivers::Capture> = session.iter().map(|&i| &rec.captures[i]).collect();
        let mut frames = hydra::pipeline::decode_all(&caps, &rec.source).unwrap();
        let truth: Vec<hydra::observe::Mask> =
            frames.iter_mut().map(|f| f.mask.take().unwrap()).collect();
        let selected: Vec<usize> = (0..caps.len()).collect();
        let inputs = hydra::pipeline::Inputs {
            source: &rec.source,
            captures: &caps,
            frames: &frames,
            selected: &selected,
        };
        let joints =
            hydra::pipeline::joint_values(&model, &caps, &cfg.camera.joint_states, "real").unwrap();
        let masks =
            hydra::pipeline::masks::motion_stage(&motion, &model, &inputs, &joints).unwrap();
        for ((m, t), &i) in masks.iter().zip(&truth).zip(&session) {
            assert_eq!((m.width, m.height), (t.width, t.height));
            let on = m
                .data
                .iter()
                .zip(&t.data)
                .filter(|(a, b)| **a && **b)
                .count();
            assert!(
                on >= 1000,
                "session {session:?} configuration {i}: {on} of {} motion-mask pixels on the robot",
                m.count()
            );
        }
        let mut short = rec.clone();
        short.captures = caps
            .iter()
            .map(|c| {
                let mut c = (*c).clone();
                c.mask = None;
                c
            })
            .collect();
        let r = hydra::pipeline::calibrate_recording(
            &motion,
            &model,
            &short,
            None,
            0,
            hydra::pipeline::Stages::new(),
        )
        .unwrap();
        let (dt, dr) = difference(&iso(&r), &full);
        let sigma = nalgebra::Vector3::from(r.stddev_mm).norm();
        assert!(
            dt <= 3.0 * sigma,
            "session {session:?}: {dt:.1} mm / {dr:.2} deg from the full set, stddev {:?} mm",
            r.stddev_mm
        );
    }
}
