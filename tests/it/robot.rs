//! The robot model (URDF, forward kinematics, meshes) and the registration on synthetic data.

use super::util::*;
use hydra::register::{register, Configuration, RegisterParams};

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
    let model = hydra::robot::RobotModel::load(robot, 40_000).unwrap();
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
        let other = hydra::robot::RobotModel {
            robot: model.robot.clone(),
            samples: hydra::robot::sample_surfaces(&model.meshes, 4000),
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
        configs.push(Configuration::new(
            observed,
            pts,
            nrm,
            model.samples.link.clone(),
        ));
    }
    let refs: Vec<&Configuration> = configs.iter().collect();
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

#[test]
fn link_screws_match_finite_differences_of_forward_kinematics() {
    // Panda: revolute joints and prismatic fingers (one mimicking the other).
    for (urdf, root) in [
        (xarm_urdf(), "link_base"),
        (
            fixtures().join("example-robot-data/robots/panda_description/urdf/panda.urdf"),
            "panda_link0",
        ),
    ] {
        let robot = Robot::from_urdf_file(&urdf, Some(root), &packages()).unwrap();
        let names = robot.actuated_joints();
        let mut rng = Rng::new(3);
        for _ in 0..5 {
            let values: Vec<f64> = names.iter().map(|_| rng.uniform() * 0.04).collect();
            let q = robot.joint_values(&names, &values, "test").unwrap();
            let screws = robot.link_screws(&q);
            let x = Point3::new(0.1, -0.05, 0.2);
            for (slot, _) in names.iter().enumerate() {
                let h = 1e-6;
                let moved = |d: f64| {
                    let mut v = values.clone();
                    v[slot] += d;
                    let q = robot.joint_values(&names, &v, "test").unwrap();
                    robot.link_poses(&q)
                };
                let (plus, minus, at) = (moved(h), moved(-h), robot.link_poses(&q));
                for (link, chain) in screws.iter().enumerate() {
                    // A point fixed to the link, where it is now.
                    let p = at[link] * x;
                    let fd = ((plus[link] * x) - (minus[link] * x)) / (2.0 * h);
                    let want: Vector3<f64> = chain
                        .iter()
                        .filter(|s| s.joint == slot)
                        .map(|s| s.omega.cross(&p.coords) + s.v)
                        .sum();
                    assert!(
                        (fd - want).norm() < 1e-6,
                        "{} link {link} joint {}: fd {fd:?} vs screw {want:?}",
                        urdf.display(),
                        names[slot]
                    );
                }
            }
        }
    }
}
