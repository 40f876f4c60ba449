//! Files a user drops into a ROS 2 cell to carry a result without Hydra running: a URDF joint
//! (base -> camera link, for the robot description) and a Python launch file running tf2's
//! `static_transform_publisher` (Humble and later: the `--x ... --qw` arguments).

use drivers::msg::TransformStamped;

use crate::publish::to_iso;

/// `x` with enough digits that the transform is kept to well under a micrometre / microradian.
fn num(x: f64) -> String {
    let s = format!("{x:.9}");
    if s == "-0.000000000" {
        "0.000000000".into()
    } else {
        s
    }
}

/// XML attribute text: the five characters XML escapes.
fn xml(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

/// A Python string literal.
fn py(s: &str) -> String {
    serde_json::to_string(s).expect("a string serialises")
}

/// A fixed URDF joint from `t`'s parent to its child (`rpy`: URDF's fixed-axis roll, pitch,
/// yaw, R = Rz(yaw) Ry(pitch) Rx(roll)), with `note` as a comment above it.
pub fn urdf_joint(t: &TransformStamped, note: &str) -> String {
    let iso = to_iso(t);
    let (r, p, y) = iso.rotation.euler_angles();
    let v = iso.translation.vector;
    let note = note.replace("--", "- -");
    format!(
        "<!-- {note} -->\n<joint name=\"{}\" type=\"fixed\">\n  <parent link=\"{}\"/>\n  <child link=\"{}\"/>\n  <origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>\n</joint>\n",
        xml(&format!("hydra_{}_joint", t.child_frame_id)),
        xml(&t.header.frame_id),
        xml(&t.child_frame_id),
        num(v.x),
        num(v.y),
        num(v.z),
        num(r),
        num(p),
        num(y)
    )
}

/// A ROS 2 launch file publishing `t` on /tf_static with tf2_ros' static_transform_publisher.
pub fn launch_file(t: &TransformStamped, note: &str) -> String {
    let [x, y, z] = t.translation;
    let [qx, qy, qz, qw] = t.rotation;
    let args: Vec<String> = [
        ("--x", num(x)),
        ("--y", num(y)),
        ("--z", num(z)),
        ("--qx", num(qx)),
        ("--qy", num(qy)),
        ("--qz", num(qz)),
        ("--qw", num(qw)),
        ("--frame-id", t.header.frame_id.clone()),
        ("--child-frame-id", t.child_frame_id.clone()),
    ]
    .iter()
    .flat_map(|(k, v)| [py(k), py(v)])
    .collect();
    let note: String = note.lines().map(|l| format!("# {l}\n")).collect();
    format!(
        "{note}# Run: ros2 launch hydra_camera.launch.py\nfrom launch import LaunchDescription\nfrom launch_ros.actions import Node\n\n\ndef generate_launch_description():\n    return LaunchDescription([\n        Node(\n            package=\"tf2_ros\",\n            executable=\"static_transform_publisher\",\n            name=\"hydra_camera_tf\",\n            arguments=[\n{}            ],\n        ),\n    ])\n",
        args.chunks(2)
            .map(|kv| format!("                {}, {},\n", kv[0], kv[1]))
            .collect::<String>()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::publish::to_msg;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    #[test]
    fn the_urdf_origin_is_the_transform() {
        let iso = Isometry3::from_parts(
            Translation3::new(0.4, -1.25, 0.75),
            UnitQuaternion::from_euler_angles(0.3, -1.1, 2.9),
        );
        let t = to_msg(&iso, "link_base", "camera_link", Default::default());
        let j = urdf_joint(&t, "a -- note");
        assert!(j.contains("<parent link=\"link_base\"/>"), "{j}");
        assert!(
            j.contains("rpy=\"0.300000000 -1.100000000 2.900000000\""),
            "{j}"
        );
        assert!(!j[4..j.find("-->").unwrap()].contains("--"), "{j}");
        let l = launch_file(&t, "line 1\nline 2");
        assert!(l.starts_with("# line 1\n# line 2\n"), "{l}");
        assert!(l.contains("\"--frame-id\", \"link_base\""), "{l}");
        // Names from the outside cannot break out of the strings.
        let mut odd = t.clone();
        odd.child_frame_id = "cam\"<x>\n".into();
        assert!(urdf_joint(&odd, "").contains("cam&quot;&lt;x&gt;\n\"/>"));
        assert!(launch_file(&odd, "").contains("\"cam\\\"<x>\\n\""));
    }
}
