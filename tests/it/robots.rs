//! Robots nobody on the project described: Gepetto's example-robot-data as pip packages it
//! (installed into target/peers by tests/setup-peers.sh): 69 URDFs of arms, hands, legged,
//! flying and humanoid robots, with STL, COLLADA and OBJ meshes written by many exporters.

use super::util::*;
use hydra::config::input::RobotConfig;

/// The package's share folder (the `package://example-robot-data/...` root).
fn example_robot_data() -> PathBuf {
    let d = root().join("target/peers/cmeel.prefix/share/example-robot-data");
    assert!(d.is_dir(), "{d:?} is missing: run tests/setup-peers.sh");
    d
}

fn robot_config(urdf: &Path, root_link: Option<&str>) -> RobotConfig {
    RobotConfig {
        urdf: urdf.to_path_buf(),
        root_link: root_link.map(str::to_string),
        packages: [("example-robot-data".to_string(), example_robot_data())]
            .into_iter()
            .collect(),
        mesh_points: 20000,
    }
}

fn urdfs(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            urdfs(&p, out);
        } else if p.extension().is_some_and(|x| x == "urdf") {
            out.push(p);
        }
    }
}

/// Every URDF of the package loads (description, meshes, surface samples) or is refused with
/// an error naming the file and what is wrong, never a panic. Those that once failed for
/// Hydra's own reasons load: binary STLs whose header starts with "solid" (bolt, solo12,
/// tiago_pro), `<texture />` without a file (iCub), velocity limits of 0 (double pendulum,
/// Romeo, TIAGo dual, Iris). What is refused is broken in the files themselves.
#[test]
fn every_urdf_of_example_robot_data_loads_or_is_refused_naming_why() {
    let base = example_robot_data();
    let mut all = Vec::new();
    urdfs(&base.join("robots"), &mut all);
    all.sort();
    assert!(all.len() >= 60, "{} URDFs", all.len());
    let mut loaded = Vec::new();
    let mut refused = Vec::new();
    for path in &all {
        let name = path
            .strip_prefix(base.join("robots"))
            .unwrap()
            .display()
            .to_string();
        let cfg = robot_config(path, None);
        match std::panic::catch_unwind(|| hydra::pipeline::load_robot(&cfg)) {
            Err(_) => panic!("{name}: loading it panicked"),
            Ok(Ok(model)) => {
                assert!(!model.samples.points.is_empty(), "{name}: no samples");
                assert!(
                    model
                        .samples
                        .points
                        .iter()
                        .all(|p| p.coords.iter().all(|v| v.is_finite())),
                    "{name}: a sample is not finite"
                );
                loaded.push(name);
            }
            Ok(Err(e)) => refused.push((name, e.to_string())),
        }
    }
    eprintln!("{} loaded, {} refused:", loaded.len(), refused.len());
    for (name, why) in &refused {
        eprintln!("  {name}: {why}");
    }
    for must in [
        "ur_description/urdf/ur3_robot.urdf",
        "ur_description/urdf/ur5_robot.urdf",
        "ur_description/urdf/ur10_robot.urdf",
        "ur_description/urdf/ur5_gripper.urdf",
        "kinova_description/robots/kinova.urdf",
        "z1_description/urdf/z1.urdf",
        "so_arm_description/urdf/so100.urdf",
        "so_arm_description/urdf/so101.urdf",
        "panda_description/urdf/panda.urdf",
        "xarm_description/urdf/xarm7.urdf",
        "bolt_description/robots/bolt.urdf",
        "solo_description/robots/solo12.urdf",
        "tiago_pro_description/robots/tiago_pro.urdf",
        "icub_description/robots/icub.urdf",
        "double_pendulum_description/urdf/double_pendulum.urdf",
        "tiago_description/robots/tiago_dual.urdf",
    ] {
        assert!(
            loaded.iter().any(|n| n == must),
            "{must} does not load: {:?}",
            refused.iter().find(|(n, _)| n == must)
        );
    }
    // Each refusal names the file it is about and says what is wrong with it.
    for (name, why) in &refused {
        let file = Path::new(name).file_name().unwrap().to_string_lossy();
        let names_a_file = why.contains(&*file)
            || why.contains(".dae")
            || why.contains(".stl")
            || why.contains(".STL")
            || why.contains(".mesh")
            || why.contains("no surface");
        assert!(names_a_file, "{name}: {why}");
    }
    assert!(refused.len() <= 10, "{refused:?}");
}

/// Arms of other makers in the simulated cell (D435, 10 configurations, as `hydra sim`):
/// each is calibrated to within 3 mm / 0.1° of the truth. Measured here (release, seed 0):
/// UR5 0.71, UR10 0.98, Kinova j2s6s200 1.18, Unitree Z1 0.88, SO-100 0.18 mm (the xArm's
/// `hydra sim`: 0.2-0.4 mm); with exact depth the Kinova is at 0.06-0.12 mm, so what the thin
/// arms lose is the depth noise's, not the model's.
#[test]
fn arms_of_other_makers_calibrate_in_the_simulated_cell() {
    let base = example_robot_data().join("robots");
    for (urdf, root_link, near) in [
        ("ur_description/urdf/ur5_robot.urdf", "base_link", false),
        ("ur_description/urdf/ur10_robot.urdf", "base_link", false),
        ("kinova_description/robots/kinova.urdf", "base", false),
        ("z1_description/urdf/z1.urdf", "link00", false),
        // A 40 cm arm: the camera closer, aimed lower.
        ("so_arm_description/urdf/so100.urdf", "base", true),
    ] {
        let mut cfg = sim_config();
        cfg.robot = robot_config(&base.join(urdf), Some(root_link));
        if near {
            cfg.sim.distance = [0.5, 0.7];
            cfg.sim.target = [0.0, 0.0, 0.12];
        }
        let out = hydra::sim::job::run_sim(
            &cfg.robot,
            &cfg.sim,
            &hydra::commands::pipeline(&cfg),
            hydra::sim::sensor::CameraModel::D435,
            None,
            0,
        )
        .unwrap_or_else(|e| panic!("{urdf}: {e}"));
        eprintln!(
            "{urdf}: {:.2} mm {:.3} deg",
            out.translation_error_mm, out.rotation_error_deg
        );
        assert!(
            out.translation_error_mm < 3.0 && out.rotation_error_deg < 0.1,
            "{urdf}: {} mm {} deg",
            out.translation_error_mm,
            out.rotation_error_deg
        );
        assert!(out
            .result
            .stddev_mm
            .iter()
            .all(|s| s.is_finite() && *s > 0.0));
    }
}
