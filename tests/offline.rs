//! Integration tests on the bundled real recording (xArm 7 + RealSense D435) and on inputs
//! broken on purpose. One test binary, so the crate graph links once.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use drivers::bag::{write_bag, Bag};
use drivers::msg::{Image, JointState, RosMessage};
use drivers::npy::{Npy, NpyData};
use hydra::config::Config;
use hydra::observe::{depth_from_image, mask_from_image};
use hydra::offline::{read_recording, run, OfflineOptions};
use hydra::register::{register, ConfigData, RegisterParams};
use hydra::report::CalibrationResult;
use hydra::rng::Rng;
use hydra::robot::Robot;
use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

const DEPTH: &str = "/camera/camera/aligned_depth_to_color/image_raw";
const MASK: &str = "/camera/camera/color/robot_mask";
const JOINTS: &str = "/joint_states";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}
fn fixtures() -> PathBuf {
    root().join("tests/fixtures")
}
fn config_path() -> PathBuf {
    root().join("config/xarm7_realsense.toml")
}
fn config() -> Config {
    Config::load(&config_path()).unwrap()
}
fn xarm_urdf() -> PathBuf {
    fixtures().join("example-robot-data/robots/xarm_description/urdf/xarm7.urdf")
}
fn packages() -> HashMap<String, PathBuf> {
    HashMap::from([(
        "example-robot-data".to_string(),
        fixtures().join("example-robot-data"),
    )])
}
fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hydra-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The authors' result on all 10 configurations (data README), T_base_optical.
fn reference() -> Isometry3<f64> {
    let m = Matrix4::new(
        0.056880, 0.025621, -0.998052, 1.230575, 0.997775, -0.036309, 0.055932, -0.232904,
        -0.034806, -0.999012, -0.027630, 0.352675, 0.0, 0.0, 0.0, 1.0,
    );
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rot)
}

fn iso(r: &CalibrationResult) -> Isometry3<f64> {
    r.transform()
}

fn difference(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    (
        (a.translation.vector - b.translation.vector).norm() * 1e3,
        a.rotation.angle_to(&b.rotation).to_degrees(),
    )
}

/// The result with its timings zeroed, for bit-for-bit comparisons.
fn without_timings(mut r: CalibrationResult) -> String {
    r.metrics.solve_seconds = 0.0;
    r.metrics.total_seconds = 0.0;
    r.stage_seconds.clear();
    r.to_json()
}

// ---------------------------------------------------------------- acceptance on real data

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
    let bag = read_recording(
        &cfg,
        &cfg.resolve(cfg.recording.path.as_ref().unwrap()),
        &robot,
    )
    .unwrap();
    assert_eq!(bag.captures.len(), 10);
    let folder = read_recording(&cfg, &fixtures().join("xarm7_realsense_folder"), &robot).unwrap();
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
        &cfg,
        &cfg.resolve(cfg.recording.path.as_ref().unwrap()),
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

// ---------------------------------------------------------------- robot model

/// Forward kinematics of the xArm 7 written out by hand from its URDF: each joint is
/// Trans(xyz) · Rx(roll) · Rz(q) (all pitch and yaw are 0 in this URDF).
fn xarm_fk_by_hand(q: &[f64; 7]) -> Matrix4<f64> {
    #[allow(clippy::approx_constant)]
    let h = 1.5708; // the URDF's rounded pi/2, not FRAC_PI_2
    let joints: [([f64; 3], f64); 7] = [
        ([0.0, 0.0, 0.267], 0.0),
        ([0.0, 0.0, 0.0], -h),
        ([0.0, -0.293, 0.0], h),
        ([0.0525, 0.0, 0.0], h),
        ([0.0775, -0.3425, 0.0], h),
        ([0.0, 0.0, 0.0], h),
        ([0.076, 0.097, 0.0], -h),
    ];
    let mut t = Matrix4::identity();
    for ((xyz, roll), qi) in joints.iter().zip(q) {
        let (s, c) = roll.sin_cos();
        let trans = Matrix4::new(
            1.0, 0.0, 0.0, xyz[0], 0.0, 1.0, 0.0, xyz[1], 0.0, 0.0, 1.0, xyz[2], 0.0, 0.0, 0.0, 1.0,
        );
        let rx = Matrix4::new(
            1.0, 0.0, 0.0, 0.0, 0.0, c, -s, 0.0, 0.0, s, c, 0.0, 0.0, 0.0, 0.0, 1.0,
        );
        let (sq, cq) = qi.sin_cos();
        let rz = Matrix4::new(
            cq, -sq, 0.0, 0.0, sq, cq, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        );
        t = t * trans * rx * rz;
    }
    t
}

#[test]
fn xarm_forward_kinematics_matches_the_urdf_by_hand() {
    let robot = Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages()).unwrap();
    assert_eq!(
        robot.actuated_joints(),
        (1..=7).map(|i| format!("joint{i}")).collect::<Vec<_>>()
    );
    let link7 = robot.link_index("link7").unwrap();
    let mut rng = Rng::new(9);
    for k in 0..20 {
        let q: [f64; 7] = std::array::from_fn(|_| {
            if k == 0 {
                0.0
            } else {
                (rng.uniform() - 0.5) * 4.0
            }
        });
        // Joint states arrive in another order than the URDF: matched by name.
        let names: Vec<String> = (1..=7).rev().map(|i| format!("joint{i}")).collect();
        let pos: Vec<f64> = q.iter().rev().copied().collect();
        let values = robot.joint_values(&names, &pos, "test").unwrap();
        let got = robot.link_poses(&values)[link7].to_homogeneous();
        let want = xarm_fk_by_hand(&q);
        assert!((got - want).norm() < 1e-9, "q = {q:?}\n{got}\n{want}");
    }
    // At zero the flange sits at x = 0.0525 + 0.0775 + 0.076... as the joint origins add up.
    let zero = xarm_fk_by_hand(&[0.0; 7]);
    assert!((zero[(0, 3)] - 0.206).abs() < 1e-3, "{zero}");
}

#[test]
fn collada_meshes_load_with_node_transforms_and_units() {
    // The Panda's COLLADA visuals and STL collisions describe the same bodies: their bounding
    // boxes agree only if node transforms and the unit scale are applied.
    let base = fixtures().join("example-robot-data/robots/panda_description/meshes");
    for link in ["link0", "link1", "link4", "link7", "hand", "finger"] {
        let dae =
            hydra::robot::mesh::load_mesh_file(&base.join(format!("visual/{link}.dae"))).unwrap();
        let stl = hydra::robot::mesh::load_mesh_file(&base.join(format!("collision/{link}.stl")))
            .unwrap();
        let bounds = |m: &hydra::robot::TriMesh| {
            let mut lo = Vector3::repeat(f64::INFINITY);
            let mut hi = Vector3::repeat(f64::NEG_INFINITY);
            for v in &m.vertices {
                lo = lo.inf(&v.coords);
                hi = hi.sup(&v.coords);
            }
            (lo, hi)
        };
        let (a, b) = (bounds(&dae), bounds(&stl));
        assert!(
            (a.0 - b.0).norm() < 0.02 && (a.1 - b.1).norm() < 0.02,
            "{link}: {a:?} vs {b:?}"
        );
    }
}

#[test]
fn urdf_primitives_mimic_and_relative_paths() {
    let dir = tmp("urdf");
    let stl = std::fs::read(
        fixtures().join("example-robot-data/robots/xarm_description/meshes/xarm7/visual/link1.stl"),
    )
    .unwrap();
    std::fs::create_dir_all(dir.join("meshes")).unwrap();
    std::fs::write(dir.join("meshes/l1.stl"), stl).unwrap();
    let urdf = r#"<robot name="r">
      <link name="base"><visual><geometry><box size="0.1 0.2 0.3"/></geometry></visual></link>
      <link name="l1"><visual><origin xyz="0 0 0.1"/><geometry><mesh filename="meshes/l1.stl" scale="2 2 2"/></geometry></visual></link>
      <link name="l2"><visual><geometry><cylinder radius="0.05" length="0.2"/></geometry></visual></link>
      <link name="l3"><visual><geometry><sphere radius="0.03"/></geometry></visual></link>
      <joint name="a" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="b" type="prismatic"><parent link="l1"/><child link="l2"/><origin xyz="0.1 0 0"/><axis xyz="1 0 0"/><limit lower="0" upper="0.5" effort="1" velocity="1"/></joint>
      <joint name="c" type="continuous"><parent link="l2"/><child link="l3"/><axis xyz="0 1 0"/><mimic joint="a" multiplier="2" offset="0.1"/></joint>
      <transmission name="t"><type>x</type></transmission>
      <gazebo reference="l1"><material>Red</material></gazebo>
    </robot>"#;
    let path = dir.join("r.urdf");
    std::fs::write(&path, urdf).unwrap();
    let robot = Robot::from_urdf_file(&path, None, &HashMap::new()).unwrap();
    assert_eq!(robot.actuated_joints(), vec!["a", "b"]);
    let q = robot
        .joint_values(&["b".into(), "a".into()], &[0.3, 0.5], "t")
        .unwrap();
    let poses = robot.link_poses(&q);
    let l2 = robot.link_index("l2").unwrap();
    let l3 = robot.link_index("l3").unwrap();
    // l2 = Rz(0.5) * (0.1 + 0.3, 0, 0)
    let want = Point3::new(0.4 * 0.5f64.cos(), 0.4 * 0.5f64.sin(), 0.0);
    assert!((poses[l2] * Point3::origin() - want).norm() < 1e-12);
    let mimic = poses[l2].rotation.inverse() * poses[l3].rotation;
    assert!(
        (mimic.angle() - 1.1).abs() < 1e-12,
        "mimic angle {}",
        mimic.angle()
    );
    let meshes = hydra::robot::link_meshes(&robot).unwrap();
    assert!((meshes[0].area() - 2.0 * (0.02 + 0.03 + 0.06)).abs() < 1e-12);
    let unscaled = hydra::robot::mesh::load_mesh_file(&dir.join("meshes/l1.stl")).unwrap();
    assert!(
        (meshes[1].area() / unscaled.area() - 4.0).abs() < 1e-9,
        "URDF scale applies"
    );
}

// ---------------------------------------------------------------- registration

/// Three or more configurations of the xArm, seen from a known camera pose: noise-free surface
/// points plus 30 % outliers.
#[test]
fn synthetic_registration_with_outliers_recovers_the_transform() {
    let robot = Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages()).unwrap();
    let model = hydra::model::RobotModel::load(robot, 40_000, &mut Rng::new(1)).unwrap();
    let truth = Isometry3::from_parts(
        Translation3::new(1.2, -0.25, 0.35),
        UnitQuaternion::from_euler_angles(-1.6, 0.03, 1.55),
    );
    let mut rng = Rng::new(2);
    let mut configs = Vec::new();
    for c in 0..5 {
        let q: Vec<f64> = model
            .robot
            .joints
            .iter()
            .map(|_| (rng.uniform() - 0.5) * 1.5 + if c == 0 { 0.0 } else { 0.2 })
            .collect();
        let (pts, nrm) = model.posed(&q);
        // Observed: other surface samples of the same robot (front-facing ones), in the camera frame.
        let other = hydra::model::RobotModel {
            robot: model.robot.clone(),
            samples: hydra::robot::sample_surfaces(&model.meshes, 4000, &mut rng),
            meshes: model.meshes.clone(),
        };
        let (obs_base, obs_n) = other.posed(&q);
        let cam = truth.translation.vector;
        let mut observed: Vec<Point3<f64>> = obs_base
            .iter()
            .zip(&obs_n)
            .filter(|(p, n)| n.dot(&(cam - p.coords)) > 0.0) // faces the camera (either winding)
            .chain(
                obs_base
                    .iter()
                    .zip(&obs_n)
                    .filter(|(p, n)| n.dot(&(cam - p.coords)) <= 0.0),
            )
            .map(|(p, _)| truth.inverse() * p)
            .take(1400)
            .collect();
        let inliers = observed.len();
        let centre = observed.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / inliers as f64;
        for _ in 0..inliers * 3 / 7 {
            // 30 % of all points: clutter within 0.3 m of the robot
            observed.push(Point3::from(
                centre
                    + Vector3::new(
                        rng.uniform() - 0.5,
                        rng.uniform() - 0.5,
                        rng.uniform() - 0.5,
                    ) * 0.6,
            ));
        }
        configs.push(ConfigData::new(
            observed,
            pts,
            nrm,
            model.samples.link.clone(),
        ));
    }
    let refs: Vec<&ConfigData> = configs.iter().collect();
    let reg = register(
        &refs,
        &RegisterParams {
            translation_tolerance: 1e-7,
            rotation_tolerance: 1e-7,
            ..Default::default()
        },
        &mut Rng::new(3),
    )
    .unwrap();
    let (dt, dr) = difference(&reg.transform, &truth);
    assert!(dt < 0.1 && dr < 0.01, "{dt:.4} mm {dr:.5} deg");
}

// ---------------------------------------------------------------- broken inputs

/// The fixture bag's messages, to be edited and written back.
fn bag_messages() -> Vec<(String, String, u64, Vec<u8>)> {
    let bag = Bag::open(&fixtures().join("xarm7_realsense.mcap")).unwrap();
    let mut v = Vec::new();
    for (name, t) in &bag.topics {
        for m in &t.messages {
            v.push((
                name.clone(),
                t.type_name.clone(),
                m.log_time,
                m.data.clone(),
            ));
        }
    }
    v.sort_by_key(|m| m.2);
    v
}

fn write_messages(path: &Path, msgs: &[(String, String, u64, Vec<u8>)]) {
    let refs: Vec<(&str, &str, u64, Vec<u8>)> = msgs
        .iter()
        .map(|(a, b, t, d)| (a.as_str(), b.as_str(), *t, d.clone()))
        .collect();
    write_bag(path, &refs).unwrap();
}

/// Runs `hydra offline` on a bag edited by `edit`, expecting failure; returns the error text.
fn offline_error(name: &str, edit: impl FnMut(&mut Vec<(String, String, u64, Vec<u8>)>)) -> String {
    let mut edit = edit;
    let dir = tmp(name);
    let mut msgs = bag_messages();
    edit(&mut msgs);
    let bag = dir.join("edited.mcap");
    write_messages(&bag, &msgs);
    let out = hydra_cli(&[
        "offline",
        "--config",
        config_path().to_str().unwrap(),
        "--recording",
        bag.to_str().unwrap(),
    ]);
    assert!(!out.0, "{name}: expected failure, got success: {}", out.1);
    out.2
}

/// (success, stdout, stderr) of the hydra binary.
fn hydra_cli(args: &[&str]) -> (bool, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_hydra"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn edit_images(
    msgs: &mut [(String, String, u64, Vec<u8>)],
    topic: &str,
    which: impl Fn(usize) -> bool,
    f: impl Fn(&mut Image),
) {
    for (k, m) in msgs.iter_mut().filter(|m| m.0 == topic).enumerate() {
        if which(k) {
            let mut img = Image::decode(&m.3).unwrap();
            f(&mut img);
            m.3 = img.encode();
        }
    }
}

#[test]
fn missing_topic_is_named() {
    let e = offline_error("missing-topic", |m| m.retain(|x| x.0 != MASK));
    assert!(e.contains(MASK) && e.contains("not in recording"), "{e}");
}

#[test]
fn urdf_joint_absent_from_joint_states_is_named() {
    let e = offline_error("missing-joint", |msgs| {
        for m in msgs.iter_mut().filter(|m| m.0 == JOINTS) {
            let mut js = JointState::decode(&m.3).unwrap();
            let i = js.name.iter().position(|n| n == "joint3").unwrap();
            js.name[i] = "elbow".into();
            m.3 = js.encode();
        }
    });
    assert!(e.contains("joint3") && e.contains(JOINTS), "{e}");
}

#[test]
fn unsupported_depth_encoding_is_named() {
    let e = offline_error("encoding", |m| {
        edit_images(m, DEPTH, |_| true, |img| img.encoding = "bgr8".into())
    });
    assert!(e.contains("unsupported depth encoding `bgr8`"), "{e}");
}

#[test]
fn image_and_depth_of_different_sizes() {
    let e = offline_error("sizes", |m| {
        edit_images(
            m,
            MASK,
            |k| k == 2,
            |img| {
                // crop the mask to 640 columns
                let (w, h) = (img.width as usize, img.height as usize);
                img.data = (0..h)
                    .flat_map(|y| img.data[y * w..y * w + 640].to_vec())
                    .collect();
                img.width = 640;
                img.step = 640;
            },
        )
    });
    assert!(
        e.contains("same size") && e.contains("configuration 2"),
        "{e}"
    );
}

#[test]
fn empty_mask_is_named() {
    let e = offline_error("empty-mask", |m| {
        edit_images(
            m,
            MASK,
            |k| k == 4,
            |img| img.data.iter_mut().for_each(|v| *v = 0),
        )
    });
    assert!(
        e.contains("mask is empty") && e.contains("configuration 4"),
        "{e}"
    );
}

#[test]
fn fewer_than_three_configurations() {
    let e = offline_error("two-configurations", |msgs| {
        // keep the first 13 s: two dwells
        let t0 = msgs[0].2;
        msgs.retain(|m| m.2 < t0 + 13_000_000_000);
    });
    assert!(e.contains("fewer than 3 usable configurations"), "{e}");
    let (ok, _, e) = hydra_cli(&[
        "offline",
        "--config",
        config_path().to_str().unwrap(),
        "--configurations",
        "0,1",
    ]);
    assert!(!ok && e.contains("fewer than 3"), "{e}");
    let (ok, _, e) = hydra_cli(&[
        "offline",
        "--config",
        config_path().to_str().unwrap(),
        "--configurations",
        "0,1,12",
    ]);
    assert!(!ok && e.contains("configuration 12 does not exist"), "{e}");
}

#[test]
fn truncated_and_garbage_mcap() {
    let dir = tmp("truncated");
    let bytes = std::fs::read(fixtures().join("xarm7_realsense.mcap")).unwrap();
    for (name, data) in [
        ("cut.mcap", &bytes[..bytes.len() / 2]),
        ("head.mcap", &bytes[..100]),
        ("garbage.mcap", &b"not an mcap file at all"[..]),
    ] {
        let p = dir.join(name);
        std::fs::write(&p, data).unwrap();
        let (ok, _, e) = hydra_cli(&[
            "offline",
            "--config",
            config_path().to_str().unwrap(),
            "--recording",
            p.to_str().unwrap(),
        ]);
        assert!(!ok, "{name}");
        assert!(e.contains(name) && e.contains("MCAP"), "{name}: {e}");
        assert!(!e.contains("panicked"), "{e}");
    }
}

/// A copy of the config with `edit` applied to its text, absolute paths for the fixtures.
fn edited_config(name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let dir = tmp(name);
    let text = std::fs::read_to_string(config_path())
        .unwrap()
        .replace("\"../tests/", &format!("\"{}/tests/", root().display()));
    let p = dir.join("config.toml");
    std::fs::write(&p, edit(text)).unwrap();
    p
}

#[test]
fn misspelt_config_key_is_named() {
    let p = edited_config("misspelt", |t| t.replace("max_points = ", "max_pionts = "));
    let (ok, _, e) = hydra_cli(&["offline", "--config", p.to_str().unwrap()]);
    assert!(
        !ok && e.contains("max_pionts") && e.contains("config.toml"),
        "{e}"
    );
    let p = edited_config("bad-value", |t| {
        t.replace(
            "max_correspondence_distance = 0.1",
            "max_correspondence_distance = -1",
        )
    });
    let (ok, _, e) = hydra_cli(&["offline", "--config", p.to_str().unwrap()]);
    assert!(!ok && e.contains("max_correspondence_distance"), "{e}");
}

#[test]
fn unknown_package_is_named() {
    let p = edited_config("package", |t| {
        t.replace("example-robot-data = ", "other-robot-data = ")
    });
    let (ok, _, e) = hydra_cli(&["offline", "--config", p.to_str().unwrap()]);
    assert!(
        !ok && e.contains("unknown package `example-robot-data`"),
        "{e}"
    );
}

#[test]
fn missing_or_corrupt_mesh_is_named() {
    // A copy of the description whose link3 mesh is missing, then corrupt.
    let dir = tmp("mesh");
    let src = fixtures().join("example-robot-data");
    let copy = |from: &Path, to: &Path| {
        for e in walk(from) {
            let rel = e.strip_prefix(from).unwrap();
            std::fs::create_dir_all(to.join(rel).parent().unwrap()).unwrap();
            std::fs::copy(&e, to.join(rel)).unwrap();
        }
    };
    copy(&src, &dir.join("erd"));
    let mesh = dir.join("erd/robots/xarm_description/meshes/xarm7/visual/link3.stl");
    let cfg_text = std::fs::read_to_string(config_path())
        .unwrap()
        .replace("\"../tests/", &format!("\"{}/tests/", root().display()));
    let cfg_text = cfg_text
        .replace(
            &format!("{}/tests/fixtures/example-robot-data\"", root().display()),
            &format!("{}\"", dir.join("erd").display()),
        )
        .replace(
            &format!(
                "{}/tests/fixtures/example-robot-data/robots",
                root().display()
            ),
            &format!("{}/robots", dir.join("erd").display()),
        );
    let cfgp = dir.join("c.toml");
    std::fs::write(&cfgp, cfg_text).unwrap();
    std::fs::remove_file(&mesh).unwrap();
    let (ok, _, e) = hydra_cli(&["offline", "--config", cfgp.to_str().unwrap()]);
    assert!(!ok && e.contains("link3.stl"), "{e}");
    std::fs::write(
        &mesh,
        b"solid broken\nfacet normal 0 0 1\nouter loop\nvertex 0 0\n",
    )
    .unwrap();
    let (ok, _, e) = hydra_cli(&["offline", "--config", cfgp.to_str().unwrap()]);
    assert!(
        !ok && e.contains("link3.stl") && !e.contains("panicked"),
        "{e}"
    );
    let mut binary = vec![0u8; 80];
    binary.extend_from_slice(&1000u32.to_le_bytes()); // claims 1000 triangles, has none
    std::fs::write(&mesh, binary).unwrap();
    let (ok, _, e) = hydra_cli(&["offline", "--config", cfgp.to_str().unwrap()]);
    assert!(
        !ok && e.contains("link3.stl") && !e.contains("panicked"),
        "{e}"
    );
}

fn walk(d: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(d).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

#[test]
fn result_is_written_atomically_and_kept_on_failure() {
    let dir = tmp("output");
    let out = dir.join("result.json");
    let (ok, stdout, e) = hydra_cli(&[
        "offline",
        "--config",
        config_path().to_str().unwrap(),
        "--configurations",
        "0,2,5,8",
        "--output",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{e}");
    assert!(
        stdout.contains("T_link_base_camera_color_optical_frame"),
        "{stdout}"
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    for key in [
        "parent_frame",
        "child_frame",
        "T_parent_child",
        "translation_m",
        "quaternion_xyzw",
        "stddev_mm",
        "stddev_deg",
        "configurations_used",
        "metrics",
    ] {
        assert!(v.get(key).is_some(), "result lacks {key}");
    }
    for key in [
        "configurations",
        "points",
        "inlier_fraction",
        "residual_rms_m",
        "iterations",
        "solve_seconds",
        "total_seconds",
    ] {
        assert!(v["metrics"].get(key).is_some(), "metrics lack {key}");
    }
    assert_eq!(v["configurations_used"], serde_json::json!([0, 2, 5, 8]));
    // A failing run leaves the earlier result as it was, and no temporary file behind.
    let (ok, _, _) = hydra_cli(&[
        "offline",
        "--config",
        config_path().to_str().unwrap(),
        "--configurations",
        "0,1",
        "--output",
        out.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert_eq!(std::fs::read_to_string(&out).unwrap(), text);
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
}

// ---------------------------------------------------------------- simulated cell

fn sim_config() -> Config {
    Config::load(&root().join("config/sim.toml")).unwrap()
}

fn sim_cell(camera: &str, seed: u64) -> hydra::sim::Cell {
    let cfg = sim_config();
    let robot = Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages()).unwrap();
    let meshes = hydra::robot::link_meshes(&robot).unwrap();
    hydra::sim::Cell::new(robot, meshes, &cfg.sim, camera, &mut Rng::new(seed)).unwrap()
}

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
    let out = hydra::sim::job::run_sim(&cfg, None, Some(&bag), 3).unwrap();
    assert!(
        out.translation_error_mm < 2.0 && out.rotation_error_deg < 0.1,
        "{} mm {} deg",
        out.translation_error_mm,
        out.rotation_error_deg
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
    let report = hydra::sim::bench::run(&cfg, &cfg.bench.small(), 0, |_| {}).unwrap();
    assert_eq!(report.runs.len(), 3);
    for r in &report.runs {
        assert!(r.success, "{r:?}");
        assert!(r.task_error_mm.is_finite() && r.task_error_px.is_finite());
    }
    assert!(report
        .table()
        .contains("success = translation error <= 10 mm"));
    let png = tmp("plot").join("bench.png");
    hydra::sim::plot::write(&png, &report).unwrap();
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (1000, 420));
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

#[test]
fn motion_then_model_segmentation_on_the_simulated_cell() {
    // The cell without its masks: motion across the session, a first estimate, then
    // model-guided masks; compared with the exact masks and the truth.
    let mut cfg = sim_config();
    cfg.sim.configurations = 8;
    cfg.segment.method = "motion".into();
    let robot = Robot::from_urdf_file(&xarm_urdf(), Some("link_base"), &packages()).unwrap();
    let meshes = hydra::robot::link_meshes(&robot).unwrap();
    let mut rng = Rng::new(21);
    let cell = hydra::sim::Cell::new(robot, meshes, &cfg.sim, "d435", &mut rng).unwrap();
    let (rec, _) = cell.session(8, 1.7e9, &mut rng).unwrap();
    let truth_masks: Vec<hydra::observe::Mask> = rec
        .captures
        .iter()
        .map(|c| mask_from_image(&c.mask.as_ref().unwrap().decode("m").unwrap(), "m").unwrap())
        .collect();
    let mut unmasked = rec.clone();
    unmasked.captures.iter_mut().for_each(|c| c.mask = None);
    let model = hydra::offline::load_robot(&cfg, 0).unwrap();
    let caps: Vec<&drivers::Capture> = unmasked.captures.iter().collect();
    let segmented = hydra::segment::pipeline::segment(&cfg, &model, &unmasked, &caps, 0).unwrap();
    for (s, t) in segmented.iter().zip(&truth_masks) {
        let m = mask_from_image(&s.mask.as_ref().unwrap().decode("m").unwrap(), "m").unwrap();
        let iou = hydra::segment::motion::iou(&m, t);
        assert!(iou >= 0.9, "configuration {}: IoU {iou:.3}", s.index);
    }
    let r = hydra::offline::calibrate(
        &cfg,
        &model,
        &unmasked,
        None,
        0,
        hydra::offline::Stages::new(),
    )
    .unwrap();
    let (dt, dr) = difference(&iso(&r), &cell.t_base_camera);
    assert!(dt < 2.0 && dr < 0.1, "{dt} mm {dr} deg");
}

#[test]
fn motion_segmentation_on_the_real_recording_agrees_with_sam2_masks() {
    let with_masks = run(&config(), &OfflineOptions::default()).unwrap();
    let mut cfg = config();
    cfg.segment.method = "motion".into();
    let without = run(&cfg, &OfflineOptions::default()).unwrap();
    let (dt, dr) = difference(&iso(&without), &iso(&with_masks));
    assert!(
        dt < 10.0 && dr < 1.0,
        "{dt:.2} mm {dr:.3} deg from the SAM 2 calibration"
    );
    assert!(without.stage_seconds.iter().any(|(s, _)| s == "segment"));
}

#[path = "it/sam2.rs"]
mod sam2;

#[path = "it/zenoh.rs"]
mod zenoh_loopback;

#[path = "it/live.rs"]
mod live;
