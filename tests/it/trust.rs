//! Results a user can trust (issue 11): the extended model recovers what the simulated cell
//! got wrong on purpose, the seed does not move the answer, a wrong answer is refused.

use hydra::sim::sensor::CameraModel;
use nalgebra::Isometry3;

use crate::util::*;

/// A session of the simulated cell whose encoders are off by known offsets and whose depth
/// reads 0.5 % long, and the truth.
fn biased_session(
    offsets_deg: &[f64],
) -> (hydra::config::Config, drivers::Recording, hydra::sim::Cell) {
    let mut cfg = sim_config();
    cfg.sim.joint_offsets = offsets_deg.iter().map(|d| d.to_radians()).collect();
    cfg.sim.d435.depth_scale = 0.005;
    let robot =
        hydra::robot::Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages()).unwrap();
    let meshes = hydra::robot::link_meshes(&robot).unwrap();
    let mut rng = hydra::rng::Rng::new(5);
    let cell = hydra::sim::Cell::new(robot, meshes, &cfg.sim, CameraModel::D435, &mut rng).unwrap();
    let (rec, _) = cell.session(10, 1.7e9, &mut rng).unwrap();
    (cfg, rec, cell)
}

fn calibrate(
    cfg: &hydra::config::Config,
    rec: &drivers::Recording,
) -> hydra::report::CalibrationResult {
    let model = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let s = hydra::commands::pipeline(cfg);
    hydra::pipeline::calibrate_recording(&s, &model, rec, None, 0, hydra::pipeline::Stages::new())
        .unwrap()
}

#[test]
fn the_extended_model_recovers_joint_offsets_and_the_depth_scale() {
    let offsets = [0.15, -0.2, 0.1, -0.15, 0.2, 0.1, -0.1];
    let (mut cfg, rec, cell) = biased_session(&offsets);
    let plain = calibrate(&cfg, &rec);
    assert!(plain.model.is_none());
    cfg.model.joint_offset_prior_deg = 0.3;
    cfg.model.depth_scale_prior = 0.01;
    let ext = calibrate(&cfg, &rec);
    let model = ext.model.as_ref().expect("the model is reported");

    // The depth scale undoes the 0.5 %: o' = (1 + s) o with 1 + s = 1 / 1.005.
    let s = &model.depth_scale;
    let truth = 1.0 / 1.005 - 1.0;
    assert!(s.estimated && s.determined, "{s:?}");
    assert!(
        (s.value - truth).abs() < 3.0 * s.stddev.max(2e-4),
        "{s:?} vs {truth}"
    );
    assert!((s.value - truth).abs() < 1e-3, "{s:?} vs {truth}");

    // Each offset the data determined lies within 3 posterior stddev of the truth (the
    // encoder's offset with the opposite sign); at least four of seven are determined.
    let determined: Vec<_> = model
        .joint_offsets
        .iter()
        .filter(|p| p.determined)
        .collect();
    assert!(determined.len() >= 4, "{:?}", model.joint_offsets);
    // The first joint turns every link but the base as the camera's yaw about the base axis
    // does: not estimated but considered, at its prior mean with its prior as its stddev.
    let j1 = &model.joint_offsets[0];
    assert!(
        !j1.estimated
            && j1.value == 0.0
            && j1.stddev == j1.prior
            && (j1.prior - 0.3).abs() < 1e-9
            && j1.note.contains("confounded with the camera pose"),
        "{j1:?}"
    );
    assert!(model.joint_offsets[1..].iter().all(|p| p.estimated));
    for (p, off) in model.joint_offsets.iter().zip(offsets) {
        assert_eq!(p.unit, "deg");
        if p.determined {
            assert!(
                (p.value + off).abs() <= 3.0 * p.stddev,
                "{}: {} ± {} vs {}",
                p.name,
                p.value,
                p.stddev,
                -off
            );
        } else {
            assert!(!p.note.is_empty(), "{p:?}");
        }
    }

    // And the camera is placed better than by the pose alone.
    let (dt_plain, _) = difference(&iso(&plain), &cell.t_base_camera);
    let (dt_ext, dr_ext) = difference(&iso(&ext), &cell.t_base_camera);
    assert!(
        dt_ext < dt_plain,
        "{dt_ext} mm with the model, {dt_plain} without"
    );
    let sd = ext.stddev_mm.iter().copied().fold(0.0, f64::max);
    assert!(
        dt_ext < 3.0 * sd.max(0.3) * 3f64.sqrt(),
        "{dt_ext} mm, stddev {sd} mm"
    );
    assert!(dr_ext < 0.3, "{dr_ext} deg");
}

#[test]
fn stored_corrections_are_applied_and_not_estimated() {
    let offsets = [0.0, -0.3, 0.2, 0.0, 0.0, 0.0, 0.0];
    let (mut cfg, rec, cell) = biased_session(&offsets);
    cfg.model.depth_scale = 1.0 / 1.005 - 1.0;
    cfg.model.joint_offsets = [("joint2".to_string(), 0.3), ("joint3".to_string(), -0.2)]
        .into_iter()
        .collect();
    let stored = calibrate(&cfg, &rec);
    let model = stored
        .model
        .as_ref()
        .expect("stored corrections are reported");
    assert!(model.joint_offsets.iter().all(|p| !p.estimated));
    assert!((model.joint_offsets[1].value - 0.3).abs() < 1e-9);
    cfg.model = Default::default();
    let bare = calibrate(&cfg, &rec);
    let (dt_stored, _) = difference(&iso(&stored), &cell.t_base_camera);
    let (dt_bare, _) = difference(&iso(&bare), &cell.t_base_camera);
    assert!(
        dt_stored < dt_bare,
        "{dt_stored} mm stored, {dt_bare} mm without"
    );

    // A joint the robot does not have is named in the error.
    cfg.model.joint_offsets = [("elbow".to_string(), 0.1)].into_iter().collect();
    let model = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let s = hydra::commands::pipeline(&cfg);
    let e = hydra::pipeline::calibrate_recording(&s, &model, &rec, None, 0, Default::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("`elbow`") && e.contains("joint1"), "{e}");
}

#[test]
fn the_seed_does_not_move_the_result() {
    let a = run(
        &config(),
        &OfflineOptions {
            seed: Some(0),
            ..Default::default()
        },
    )
    .unwrap();
    for seed in [1, 7] {
        let b = run(
            &config(),
            &OfflineOptions {
                seed: Some(seed),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(a.t_parent_child, b.t_parent_child, "seed {seed}");
        assert_eq!(a.stddev_mm, b.stddev_mm, "seed {seed}");
    }
}

#[test]
fn offline_refuses_a_wrong_result_says_why_and_keeps_the_earlier_one() {
    // Motion masks from three configurations of the real session: the answer lands metres
    // off (2.6 m / 135 deg when last measured) and must not look like a result.
    let cfg = edited_config("refused", |t| t + "\n[segment]\nmethod = \"motion\"\n");
    let dir = cfg.parent().unwrap().to_path_buf();
    let out = dir.join("result.json");
    std::fs::write(&out, "{\"earlier\": true}").unwrap();
    let (ok, stdout, stderr) = hydra_cli(&[
        "offline",
        "--config",
        cfg.to_str().unwrap(),
        "--configurations",
        "0,2,4",
        "--output",
        out.to_str().unwrap(),
    ]);
    assert!(!ok, "{stdout}\n{stderr}");
    assert!(stderr.contains("refused"), "{stderr}");
    assert!(stdout.contains("REFUSED"), "{stdout}");
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        "{\"earlier\": true}",
        "the earlier result stays"
    );
    let refused: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.refused.json")).unwrap())
            .unwrap();
    let why = refused["refused"].as_array().expect("reasons listed");
    assert!(!why.is_empty());
    let t = &refused["T_parent_child"];
    let reference: Isometry3<f64> = reference();
    let far = (t[0][3].as_f64().unwrap() - reference.translation.x).abs()
        + (t[1][3].as_f64().unwrap() - reference.translation.y).abs()
        + (t[2][3].as_f64().unwrap() - reference.translation.z).abs();
    assert!(far > 0.01, "this run was expected to be wrong: {t}");
}

#[test]
fn the_free_space_check_refuses_a_robot_put_where_the_camera_sees_through_it() {
    let (cfg, rec, cell) = biased_session(&[0.0; 7]);
    let good = calibrate(&cfg, &rec);
    let f = good
        .free_space
        .as_ref()
        .expect("checked on the frames it came from");
    assert_eq!(f.seen_through.len(), rec.captures.len());
    assert!(f.worst < 0.05, "{f:?}");
    assert!(cfg.session.gates.check(&good, None).is_empty());

    // The robot 150 mm and 8 deg from where it is: the camera sees through much of it in
    // every configuration, whatever masks such an estimate would make.
    let model = hydra::pipeline::load_robot(&cfg.robot).unwrap();
    let joints = hydra::pipeline::joint_values(
        &model,
        &rec.captures.iter().collect::<Vec<_>>(),
        &cfg.camera.joint_states,
        "sim",
    )
    .unwrap();
    let wrong = cell.t_base_camera
        * Isometry3::new(
            nalgebra::Vector3::new(0.1, -0.1, 0.05),
            nalgebra::Vector3::new(0.0, 8f64.to_radians(), 0.0),
        );
    let tol = hydra::observe::free_space::Tolerance::default();
    for (c, q) in rec.captures.iter().zip(&joints) {
        let frame = hydra::pipeline::decode(c, "sim").unwrap();
        let (pts, _) = model.posed(q);
        let at = |t: &Isometry3<f64>| {
            hydra::observe::free_space::seen_through(&pts, t, &frame.intrinsics, &frame.depth, &tol)
                .fraction()
        };
        let (truth, off) = (at(&cell.t_base_camera), at(&wrong));
        assert!(truth < 0.05, "configuration {}: {truth}", c.index);
        assert!(off > 0.25, "configuration {}: {off}", c.index);
    }

    let mut bad = good.clone();
    bad.free_space.as_mut().unwrap().seen_through[3] = 0.4;
    bad.free_space.as_mut().unwrap().worst = 0.4;
    let why = cfg.session.gates.check(&bad, None);
    assert_eq!(why.len(), 1, "{why:?}");
    assert!(
        why[0].contains("sees through 40 %") && why[0].contains("configuration 3"),
        "{why:?}"
    );
}
