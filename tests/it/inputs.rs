//! Inputs broken on purpose: each error names what was wrong, nothing panics, a result
//! already written survives.

use super::util::*;
use drivers::bag::{write_bag, Bag};
use drivers::msg::{Image, JointState, RosMessage};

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

/// Found by the `bag` fuzz target: an uncompressed chunk whose inner record claims more bytes
/// than the chunk has left (mcap 0.26 overflows on it in builds with overflow checks).
#[test]
fn a_chunk_record_overrunning_its_chunk_is_refused() {
    let dir = tmp("overrun");
    let bag = "iU1DQVAwDQoBHAAAAAAAAAAEAAAAcm9zMgAAAAAAAAAALQAAAAAAAAAJNi4wBqWgAQAAAAAAAAD///8uKjf+EyDbAACclxfgmtS/JkKs2onhAQAAAAAHAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAAdGF0ZXMAAAAAAAAAAAAAAAAAAAAAAAAAAABpaWlpaWlpaWlpaWlpaWBpaWlpaWlpaWlpaSZpadqJ4QHAWkwe2BpN8D+gqgUpon9WOh0sBAm07rTECkqHO0pf/V0=";
    let p = dir.join("overrun.mcap");
    std::fs::write(&p, base64(bag)).unwrap();
    let e = drivers::bag::BagScan::scan(&p)
        .expect_err("refused")
        .to_string();
    assert!(e.contains("overrun.mcap") && e.contains("MCAP"), "{e}");
    assert!(drivers::bag::Bag::open(&p).is_err());
}

/// Standard base64 (for a test input kept as text).
fn base64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        _ => 63,
    };
    let b: Vec<u8> = s.bytes().filter(|&c| c != b'=').map(val).collect();
    b.chunks(4)
        .flat_map(|c| {
            let n = c.iter().fold(0u32, |a, &x| (a << 6) | x as u32) << (6 * (4 - c.len()));
            let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
            bytes[..c.len() - 1].to_vec()
        })
        .collect()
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

#[test]
fn result_is_written_atomically_and_kept_on_failure() {
    let dir = tmp("output");
    let out = dir.join("result.json");
    // All ten configurations: fewer place this camera less well than its gates ask.
    let (ok, stdout, e) = hydra_cli(&[
        "offline",
        "--config",
        config_path().to_str().unwrap(),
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
    assert_eq!(
        v["configurations_used"],
        serde_json::json!([0, 1, 2, 3, 4, 5, 6, 7, 8, 9])
    );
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

/// Values a config can hold that would make the simulated cell allocate without bound, draw
/// forever or judge a moving arm at rest: each refused when the config loads, naming the key.
#[test]
fn out_of_range_values_are_refused_at_load_naming_the_key() {
    let base = "[robot]\nurdf = \"x.urdf\"\n";
    for (section, line, key) in [
        // A 4e9 x 4e9 image panicked in the renderer's allocation.
        (
            "sim",
            "width = 4000000000\nheight = 4000000000",
            "sim.width",
        ),
        ("sim", "width = 640", "sim.height"),
        // A robot cannot cover more than the image: every draw was rendered and refused.
        ("sim", "min_robot_fraction = 2.0", "sim.min_robot_fraction"),
        ("sim", "fx = 1e-300", "sim.fx"),
        ("sim", "fx = nan", "sim.fx"),
        ("sim", "configurations = 1000000000", "sim.configurations"),
        ("sim", "configurations = 0", "sim.configurations"),
        ("sim", "boxes = 100000000", "sim.boxes"),
        ("sim", "distance = [1.5, 1.1]", "sim.distance"),
        ("sim", "distance = [-1.0, 1e308]", "sim.distance"),
        ("sim", "elevation_deg = [0.0, inf]", "sim.elevation_deg"),
        ("sim", "target = [0.0, nan, 0.3]", "sim.target"),
        ("sim", "encoder_noise = -1.0", "sim.encoder_noise"),
        ("sim", "joint_offsets = [0.0, 7.0]", "sim.joint_offsets"),
        ("sim", "joint_margin = inf", "sim.joint_margin"),
        (
            "sim.d435",
            "dropout_probability = 1.5",
            "sim.d435.dropout_probability",
        ),
        ("sim.d435", "thin_pixels = 100000", "sim.d435.thin_pixels"),
        ("sim.zed", "downsample = 0", "sim.zed.downsample"),
        ("sim.zed", "smoothing = 100000", "sim.zed.smoothing"),
        (
            "sim.eye_in_hand",
            "view_distance = [0.4, inf]",
            "sim.eye_in_hand.view_distance",
        ),
        (
            "sim.eye_in_hand",
            "scene_centre = [nan, 0.0, 0.0]",
            "sim.eye_in_hand.scene_centre",
        ),
        (
            "sim.eye_in_hand",
            "max_robot_fraction = -0.5",
            "sim.eye_in_hand.max_robot_fraction",
        ),
        (
            "session",
            "max_poses = 18446744073709551615",
            "session.max_poses",
        ),
        ("session", "frames = 100000", "frames"),
        (
            "session",
            "settle_velocity = 10.0",
            "session.settle_velocity",
        ),
        (
            "session",
            "settle_velocity = nan",
            "session.settle_velocity",
        ),
        (
            "session",
            "position_tolerance = 3.0",
            "session.position_tolerance",
        ),
        (
            "session",
            "goal_time_tolerance = -1.0",
            "session.goal_time_tolerance",
        ),
        (
            "session",
            "min_free_mb = 18446744073709551615",
            "session.min_free_mb",
        ),
        // Seconds beyond what a `Duration` holds panicked where they became one.
        ("daemon", "check_period = 1e300", "daemon.check_period"),
        ("daemon", "idle_seconds = inf", "daemon.idle_seconds"),
        (
            "daemon",
            "passive_min_change = nan",
            "daemon.passive_min_change",
        ),
        ("daemon", "window = 100000000", "daemon.window"),
        (
            "daemon",
            "passive_poses = 100000000",
            "daemon.passive_poses",
        ),
        ("cell", "frame_timeout = 1e300", "cell.frame_timeout"),
        ("cell", "call_timeout = 1e300", "cell.call_timeout"),
        ("cell", "stale_after = 60.0", "cell.stale_after"),
        ("cell", "tf_wait = inf", "cell.tf_wait"),
        ("cell", "sim_fps = 1e9", "cell.sim_fps"),
        // 1e8 hypotheses exhausted the memory.
        (
            "registration",
            "hypotheses = 100000000",
            "registration.hypotheses",
        ),
        (
            "registration",
            "hypothesis_angle_deg = nan",
            "registration.hypothesis_angle_deg",
        ),
        (
            "registration",
            "hypothesis_shift = inf",
            "registration.hypothesis_shift",
        ),
        (
            "registration",
            "escalate_below = nan",
            "registration.escalate_below",
        ),
        (
            "registration",
            "ray_margin = 0.0",
            "registration.ray_margin",
        ),
        (
            "registration",
            "ray_margin = nan",
            "registration.ray_margin",
        ),
        // A margin of kilometres searches every model point for every observed one.
        (
            "registration",
            "ray_margin = 5.0",
            "registration.ray_margin",
        ),
        (
            "registration",
            "association = \"projective\"",
            "association",
        ),
        ("observe", "dilate = 1000000000000000000", "observe.dilate"),
        ("observe", "edge_threshold = nan", "observe.edge_threshold"),
        (
            "segment",
            "model_rounds = 1000000000000",
            "segment.model_rounds",
        ),
        (
            "segment",
            "motion_threshold = nan",
            "segment.motion_threshold",
        ),
        ("segment.sam2", "threads = 1000000", "segment.sam2.threads"),
        // A moving arm taken as at rest.
        ("dwell", "max_velocity = 1e9", "dwell.max_velocity"),
        ("dwell", "max_motion = nan", "dwell.max_motion"),
        ("dwell", "min_rest = -5.0", "dwell.min_rest"),
        ("dwell", "match_tolerance = 1e300", "dwell.match_tolerance"),
        // `hydra bench` drawing for ever, or keeping a billion frames.
        ("bench", "poses = 18446744073709551615", "bench.poses"),
        ("bench", "subsets = 0", "bench.subsets"),
        ("bench", "subsets = 100000000", "bench.subsets"),
        (
            "bench",
            "configurations = 1000000000",
            "bench.configurations",
        ),
        ("bench", "sizes = []", "bench.sizes"),
        ("bench", "sizes = [0]", "bench.sizes"),
        // A size above the configurations was skipped without a word.
        ("bench", "configurations = 8\nsizes = [3, 9]", "bench.sizes"),
        ("bench", "cameras = []", "bench.cameras"),
    ] {
        let text = format!("{base}[{section}]\n{line}\n");
        let e = Config::from_str(&text, Path::new("/cfg/c.toml"))
            .expect_err(line)
            .to_string();
        assert!(e.contains(key) && e.contains("c.toml"), "{line}: {e}");
    }
    // The shipped configs stay within them.
    for name in [
        "sim",
        "sim_biased",
        "sim_eye_in_hand",
        "sim_two_cameras",
        "cell",
        "xarm7_realsense",
    ] {
        Config::load(&root().join(format!("config/{name}.toml"))).unwrap();
    }
}

#[test]
fn unknown_values_are_named_with_the_allowed_ones() {
    let base = "[robot]\nurdf = \"x.urdf\"\n";
    for (section, key, bad, allowed) in [
        ("segment", "method", "mtion", "motion"),
        ("session", "cell", "simulated", "zenoh"),
        ("daemon", "policy", "sometimes", "on_request"),
        ("segment.sam2", "fit", "crop", "stretch"),
        ("sim", "camera", "kinect", "d435"),
    ] {
        let text = format!("{base}[{section}]\n{key} = \"{bad}\"\n");
        let e = Config::from_str(&text, Path::new("/cfg/c.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(bad) && e.contains(key) && e.contains(allowed) && e.contains("c.toml"),
            "{section}.{key}: {e}"
        );
    }
}

#[test]
fn urdf_with_nan_origins_or_bad_limits_is_refused_naming_the_joint() {
    let urdf = |origin: &str, limit: &str| {
        format!(
            r#"<robot name="r">
      <link name="base"><visual><geometry><box size="0.1 0.1 0.1"/></geometry></visual></link>
      <link name="l1"><visual><geometry><sphere radius="0.05"/></geometry></visual></link>
      <joint name="elbow" type="revolute"><parent link="base"/><child link="l1"/>
        <origin xyz="{origin}"/><axis xyz="0 0 1"/>{limit}</joint>
    </robot>"#
        )
    };
    let ok_limit = r#"<limit lower="-1" upper="1" effort="1" velocity="1"/>"#;
    let load = |text: String| {
        Robot::from_urdf_str(&text, Path::new("/x/r.urdf"), None, &HashMap::new())
            .map(|_| ())
            .map_err(|e| e.to_string())
    };
    load(urdf("0 0 0.1", ok_limit)).unwrap();
    for (origin, limit, what) in [
        ("0 NaN 0.1", ok_limit, "origin"),
        (
            "0 0 0.1",
            r#"<limit lower="1" upper="-1" effort="1" velocity="1"/>"#,
            "limits",
        ),
        (
            "0 0 0.1",
            r#"<limit lower="NaN" upper="1" effort="1" velocity="1"/>"#,
            "limits",
        ),
        (
            "0 0 0.1",
            r#"<limit lower="-1" upper="inf" effort="1" velocity="1"/>"#,
            "limits",
        ),
        (
            "0 0 0.1",
            r#"<limit lower="-1" upper="1" effort="1" velocity="-1"/>"#,
            "velocity",
        ),
        (
            "0 0 0.1",
            r#"<limit lower="-1" upper="1" effort="1" velocity="NaN"/>"#,
            "velocity",
        ),
    ] {
        let e = load(urdf(origin, limit)).unwrap_err();
        assert!(
            e.contains("elbow") && e.contains(what) && e.contains("r.urdf"),
            "{e}"
        );
    }
    let e =
        load(urdf("0 0 0.1", ok_limit).replace(r#"radius="0.05""#, r#"radius="-1""#)).unwrap_err();
    assert!(e.contains("l1") && e.contains("visual"), "{e}");
    // Velocity 0 is how URDFs say "not known" (example-robot-data's Bravo 7, double
    // pendulum, Romeo, TIAGo dual): the robot loads (it can be calibrated from recordings),
    // and the planner refuses to move it, naming the joint.
    let unknown = urdf(
        "0 0 0.1",
        r#"<limit lower="-1" upper="1" effort="1" velocity="0"/>"#,
    );
    let robot =
        Robot::from_urdf_str(&unknown, Path::new("/x/r.urdf"), None, &HashMap::new()).unwrap();
    let model = hydra::robot::RobotModel::load(robot, 2000).unwrap();
    let planner = hydra::plan::Planner::new(&model, Default::default()).unwrap();
    let e = planner.check_speeds().unwrap_err().to_string();
    assert!(
        e.contains("`elbow`") && e.contains("velocity limit") && e.contains("nothing was moved"),
        "{e}"
    );
    let refused = planner
        .check_move(&[0.0], &[0.5], hydra::plan::Way::New)
        .unwrap_err()
        .to_string();
    assert!(refused.contains("`elbow`"), "{refused}");
    let known = Robot::from_urdf_str(
        &urdf("0 0 0.1", ok_limit),
        Path::new("/x/r.urdf"),
        None,
        &HashMap::new(),
    )
    .unwrap();
    let model = hydra::robot::RobotModel::load(known, 2000).unwrap();
    let planner = hydra::plan::Planner::new(&model, Default::default()).unwrap();
    planner.check_speeds().unwrap();
}

#[test]
fn frames_claiming_more_pixels_than_they_hold_are_refused_before_allocation() {
    use drivers::msg::CameraInfo;
    // A depth header claiming 100000 x 100000 against a 1280 x 720 camera info.
    let e = offline_error("huge-depth", |m| {
        edit_images(
            m,
            DEPTH,
            |k| k == 0,
            |img| {
                img.width = 100_000;
                img.height = 100_000;
            },
        )
    });
    assert!(
        e.contains("100000x100000") && e.contains("camera info"),
        "{e}"
    );
    // Depth and camera info both claiming 0xFFFFFFFF square.
    let e = offline_error("huge-both", |msgs| {
        edit_images(
            msgs,
            DEPTH,
            |_| true,
            |img| {
                img.width = u32::MAX;
                img.height = u32::MAX;
            },
        );
        for m in msgs.iter_mut().filter(|m| m.0.ends_with("camera_info")) {
            let mut ci = CameraInfo::decode(&m.3).unwrap();
            ci.width = u32::MAX;
            ci.height = u32::MAX;
            m.3 = ci.encode();
        }
    });
    assert!(e.contains("more than any camera"), "{e}");
    assert!(
        !e.contains("panicked") && !e.contains("memory allocation"),
        "{e}"
    );
    // The daemon's check of such a live frame is an error, not a panic.
    let model = hydra::pipeline::load_robot(&sim_config().robot).unwrap();
    let checker = hydra::daemon::Checker::new(150);
    let frame = drivers::RgbdFrame {
        stamp: Default::default(),
        frame_id: "cam".into(),
        depth: Image {
            width: u32::MAX,
            height: u32::MAX,
            encoding: "16UC1".into(),
            step: 2,
            data: vec![0; 16],
            ..Default::default()
        },
        color: None,
        camera_info: CameraInfo {
            width: u32::MAX,
            height: u32::MAX,
            k: [900.0, 0.0, 640.0, 0.0, 900.0, 360.0, 0.0, 0.0, 1.0],
            ..Default::default()
        },
    };
    let q = vec![0.0; model.robot.joints.len()];
    let e = checker
        .check(&model, &frame, &q, &nalgebra::Isometry3::identity())
        .expect_err("refused")
        .to_string();
    assert!(e.contains("more than any camera"), "{e}");
    // And camera info with no image size is not a camera's.
    let mut small = frame.clone();
    small.camera_info.width = 0;
    let e = checker
        .check(&model, &small, &q, &nalgebra::Isometry3::identity())
        .expect_err("refused")
        .to_string();
    assert!(e.contains("image size"), "{e}");
}

#[test]
fn devices_are_neither_read_as_inputs_nor_replaced_as_outputs() {
    let cfg = config_path();
    let c = cfg.to_str().unwrap();
    let (ok, _, e) = hydra_cli(&["offline", "--config", c, "--recording", "/dev/zero"]);
    assert!(
        !ok && e.contains("/dev/zero") && e.contains("not a regular file"),
        "{e}"
    );
    let (ok, _, e) = hydra_cli(&["offline", "--config", "/dev/zero"]);
    assert!(!ok && e.contains("not a regular file"), "{e}");
    let p = edited_config("urdf-device", |t| {
        let start = t.find("urdf = ").unwrap();
        let end = start + t[start..].find('\n').unwrap();
        format!("{}urdf = \"/dev/zero\"{}", &t[..start], &t[end..])
    });
    let (ok, _, e) = hydra_cli(&["offline", "--config", p.to_str().unwrap()]);
    assert!(
        !ok && e.contains("/dev/zero") && e.contains("not a regular file"),
        "{e}"
    );
    // An output on a device is refused and the device stays one.
    let (ok, _, e) = hydra_cli(&[
        "offline",
        "--config",
        c,
        "--configurations",
        "0,2,5",
        "--output",
        "/dev/full",
    ]);
    assert!(
        !ok && e.contains("/dev/full") && e.contains("not a regular file"),
        "{e}"
    );
    use std::os::unix::fs::FileTypeExt;
    assert!(std::fs::metadata("/dev/full")
        .unwrap()
        .file_type()
        .is_char_device());
}

/// A mistyped `--output` naming an input (the recording, the config) or any file that is
/// not one of Hydra's outputs is refused before any work, the file left byte for byte; an
/// earlier result there is replaced, and `hydra sim` replaces only a session it wrote.
#[test]
fn a_mistyped_output_never_replaces_an_input() {
    let dir = tmp("mistyped-output");
    let bag = dir.join("session.mcap");
    std::fs::copy(fixtures().join("xarm7_realsense.mcap"), &bag).unwrap();
    let cfg = config_path();
    let c = cfg.to_str().unwrap();
    let toml = dir.join("cell.toml");
    std::fs::copy(&cfg, &toml).unwrap();
    let urdf = dir.join("robot.urdf");
    std::fs::write(&urdf, "<robot name=\"r\"/>").unwrap();
    // A TOML file may start as a JSON array does.
    let sections = dir.join("sections.toml");
    std::fs::write(&sections, "[robot]\nurdf = \"robot.urdf\"\n").unwrap();
    let before: Vec<Vec<u8>> = [&bag, &toml, &urdf, &sections]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let b = bag.to_str().unwrap();
    for (args, named) in [
        (
            vec!["offline", "--config", c, "--recording", b, "--output", b],
            &bag,
        ),
        (
            vec!["offline", "--config", c, "--output", toml.to_str().unwrap()],
            &toml,
        ),
        (
            vec!["offline", "--config", c, "--output", urdf.to_str().unwrap()],
            &urdf,
        ),
        (
            vec![
                "offline",
                "--config",
                c,
                "--output",
                sections.to_str().unwrap(),
            ],
            &sections,
        ),
        (vec!["crossval", "--config", c, "--output", b], &bag),
        (vec!["bench", "--config", c, "--small", "--output", b], &bag),
        (vec!["sim", "--config", c, "--output", b], &bag),
    ] {
        let (ok, _, e) = hydra_cli(&args);
        assert!(
            !ok && e.contains(&named.display().to_string()) && e.contains("not replaced"),
            "{args:?}: {e}"
        );
    }
    let after: Vec<Vec<u8>> = [&bag, &toml, &urdf, &sections]
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    assert!(before == after, "an input was changed");
    // Nothing of the refused runs was left beside them.
    assert!(!dir.join("session.refused.json").exists());
    // An earlier result (or an empty file) is replaced.
    let out = dir.join("result.json");
    std::fs::write(&out, "{\"old\": true}").unwrap();
    let (ok, _, e) = hydra_cli(&["offline", "--config", c, "--output", out.to_str().unwrap()]);
    assert!(ok, "{e}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert!(
        r.get("old").is_none() && r.get("T_parent_child").is_some(),
        "{r}"
    );
}

#[test]
fn a_flipped_byte_in_the_bag_is_an_error_or_changes_nothing() {
    // Chunk and data-section CRCs are checked: a damaged bag never changes the result
    // silently.
    let bytes = std::fs::read(fixtures().join("xarm7_realsense.mcap")).unwrap();
    let dir = tmp("flips");
    let bag = dir.join("flipped.mcap");
    let mut cfg = config();
    cfg.observe.max_points = 200;
    let opts = |r: &Path| OfflineOptions {
        recording: Some(r.to_path_buf()),
        configurations: Some(vec![0, 3, 6, 9]),
        ..Default::default()
    };
    std::fs::write(&bag, &bytes).unwrap();
    let clean = run(&cfg, &opts(&bag)).unwrap().t_parent_child;
    let mut rng = Rng::new(77);
    let (mut refused, mut unchanged) = (0, 0);
    for _ in 0..60 {
        let mut b = bytes.clone();
        let i = rng.below(b.len());
        b[i] ^= 1 << rng.below(8);
        std::fs::write(&bag, &b).unwrap();
        match run(&cfg, &opts(&bag)) {
            Err(e) => {
                assert!(e.to_string().contains("flipped.mcap"), "{e}");
                refused += 1;
            }
            Ok(r) => {
                assert_eq!(
                    r.t_parent_child, clean,
                    "byte {i}: a changed result was accepted"
                );
                unchanged += 1;
            }
        }
    }
    eprintln!("60 flips: {refused} refused, {unchanged} without effect");
}

#[test]
fn the_shipped_cell_config_loads_and_moves_nothing_by_default() {
    let cfg = Config::load(&root().join("config/cell.toml")).unwrap();
    assert!(!cfg.session.motion_enabled);
    assert_eq!(cfg.session.cell, hydra::cell::CellKind::Zenoh);
    assert_eq!(cfg.zenoh.mode, "client");
    assert!(cfg.zenoh.listen.is_empty() && !cfg.zenoh.multicast_scouting);
    assert!(cfg.daemon.operators.is_none());
    // The unit runs it as installed.
    let unit = std::fs::read_to_string(root().join("config/hydra.service")).unwrap();
    assert!(unit.contains("--config /etc/hydra/cell.toml") && unit.contains("config/cell.toml"));
    // And its commented operators section, uncommented, is valid.
    let text = std::fs::read_to_string(root().join("config/cell.toml")).unwrap();
    let i = text.find("# [daemon.operators]").unwrap();
    let open: String = text[..i].to_string()
        + &text[i..]
            .lines()
            .map(|l| l.strip_prefix("# ").unwrap_or(l))
            .collect::<Vec<_>>()
            .join("\n");
    let c = Config::from_str(&open, &root().join("config/cell.toml")).unwrap();
    let o = c.daemon.operators.unwrap();
    assert_eq!(o.trigger, vec!["operator".to_string()]);
    assert!(o.tls.unwrap()["root_ca_certificate"]
        .as_str()
        .unwrap()
        .ends_with("config/tls/ca.pem"));
}

/// .npy arrays written by numpy (versions 1-3, both byte orders, C and Fortran order) and
/// camera files written by OpenCV's FileStorage read back as what their writers hold.
#[test]
fn files_written_by_numpy_and_opencv_read_back_equal() {
    use drivers::npy::Npy;
    let dir = tmp("file-writers");
    let child = spawn_peer("file_writers.py", &[dir.display().to_string()]);
    let report = peer_report(child, "numpy / OpenCV writers");
    let nums = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let arrays = report["npy"].as_array().unwrap();
    assert!(arrays.len() >= 37, "{report}");
    for a in arrays {
        let f = a["file"].as_str().unwrap();
        let n = Npy::read(&dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        let shape: Vec<usize> = nums(&a["shape"]).iter().map(|&d| d as usize).collect();
        assert_eq!(n.shape, shape, "{f}");
        let (got, want) = (n.to_f64(), nums(&a["values"]));
        assert_eq!(got.len(), want.len(), "{f}");
        // serde_json reads decimal text to within an ulp (no `float_roundtrip`).
        if let Some(i) = (0..got.len()).find(|&i| (got[i] - want[i]).abs() > 1e-15 * want[i].abs())
        {
            panic!("{f}: element {i} is {} (numpy wrote {})", got[i], want[i]);
        }
    }
    for y in report["yaml"].as_array().unwrap() {
        let f = y["file"].as_str().unwrap();
        let ci =
            drivers::yaml::read_camera_info(&dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert_eq!((ci.width, ci.height), (640, 480), "{f}");
        assert_eq!(ci.k.to_vec(), nums(&y["k"]), "{f}");
        assert_eq!(ci.d, nums(&y["d"]), "{f}");
        assert_eq!(ci.distortion_model, y["model"].as_str().unwrap(), "{f}");
    }
    eprintln!(
        "read back {} arrays written by numpy {} and {} camera files by OpenCV {}",
        arrays.len(),
        report["numpy"],
        report["yaml"].as_array().unwrap().len(),
        report["opencv"]
    );
}

/// A stored result is checked before it is used (published on /tf_static, a planner's prior, a
/// gate's reference, stored corrections): a file edited by hand, copied from a refused result
/// or damaged is an error naming what is wrong, not a camera placed at NaN or at a pose its own
/// matrix contradicts, and `hydra publish --export` writes nothing from it. No file is `None`.
#[test]
fn a_stored_result_that_cannot_be_used_is_refused_naming_why() {
    use hydra::daemon::held::Held;
    use hydra::outputs::previous;
    use serde_json::{json, Value};
    let dir = tmp("stored-result");
    assert!(matches!(previous(&dir), Ok(None)));
    assert!(matches!(Held::read(&dir, None), Ok(None)));
    let good = run(&config(), &OfflineOptions::default()).unwrap();
    let path = dir.join("result.json");
    let write = |v: &Value| std::fs::write(&path, serde_json::to_vec_pretty(v).unwrap()).unwrap();
    let base = serde_json::to_value(&good).unwrap();
    write(&base);
    assert_eq!(previous(&dir).unwrap(), Some(good.clone()));
    assert!(matches!(Held::read(&dir, None), Ok(Some(_))));
    // Hand-typed to 4 decimals, the matrix as well: used (the quaternion is normalised).
    let mut rounded = base.clone();
    let round = |v: &mut Value| {
        for x in v.as_array_mut().unwrap() {
            if x.is_array() {
                for y in x.as_array_mut().unwrap() {
                    *y = json!((y.as_f64().unwrap() * 1e4).round() / 1e4);
                }
            } else {
                *x = json!((x.as_f64().unwrap() * 1e4).round() / 1e4);
            }
        }
    };
    round(&mut rounded["quaternion_xyzw"]);
    round(&mut rounded["translation_m"]);
    round(&mut rounded["T_parent_child"]);
    write(&rounded);
    assert!(previous(&dir).unwrap().is_some());
    let out = dir.join("ros");
    let publish_export = || {
        hydra_cli(&[
            "publish",
            "--config",
            config_path().to_str().unwrap(),
            "--result",
            path.to_str().unwrap(),
            "--export",
            out.to_str().unwrap(),
        ])
    };
    type Edit = fn(&mut Value);
    let cases: [(Edit, &str); 11] = [
        (
            |v| v["quaternion_xyzw"] = json!([0.0, 0.0, 0.0, 0.0]),
            "not a unit quaternion",
        ),
        (
            |v| v["quaternion_xyzw"][3] = json!(2.0),
            "not a unit quaternion",
        ),
        (
            |v| v["translation_m"][0] = json!(v["translation_m"][0].as_f64().unwrap() + 0.01),
            "`T_parent_child` disagrees",
        ),
        (
            |v| v["T_parent_child"][0][0] = json!(-1.0),
            "`T_parent_child` disagrees",
        ),
        (
            |v| v["translation_m"] = json!([1e6, 0.0, 0.0]),
            "within 100 m",
        ),
        (
            |v| v["refused"] = json!(["stddev 9.1 mm above 5 mm"]),
            "a refused result",
        ),
        (|v| v["stddev_mm"][1] = json!(-1.0), "`stddev_mm`"),
        (|v| v["child_frame"] = json!(""), "`child_frame`"),
        (|v| v["parent_frame"] = json!("link base"), "`parent_frame`"),
        (
            |v| v["translation_m"] = json!("0 0 0"),
            "not a Hydra result",
        ),
        (
            |v| {
                v.as_object_mut().unwrap().remove("quaternion_xyzw");
            },
            "not a Hydra result",
        ),
    ];
    for (edit, needle) in cases {
        let mut v = base.clone();
        edit(&mut v);
        write(&v);
        let e = previous(&dir).unwrap_err();
        assert!(
            e.contains(needle) && e.contains(&path.display().to_string()),
            "{needle}: {e}"
        );
        assert!(Held::read(&dir, None).is_err(), "{needle}");
        let (ok, _, stderr) = publish_export();
        assert!(!ok && stderr.contains(needle), "{needle}: {stderr}");
        assert!(!out.exists(), "{needle}: files were exported");
    }
    // Cut short, a folder in its place, and a fixed camera's result read for a camera on a link.
    let text = serde_json::to_string_pretty(&base).unwrap();
    std::fs::write(&path, &text[..text.len() / 2]).unwrap();
    assert!(previous(&dir).unwrap_err().contains("not a Hydra result"));
    write(&base);
    let e = Held::read(&dir, Some(("link7", 7))).err().unwrap();
    assert!(e.contains("not a Hydra result of this kind"), "{e}");
    std::fs::remove_file(&path).unwrap();
    std::fs::create_dir(&path).unwrap();
    assert!(previous(&dir).is_err());
}
