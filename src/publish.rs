//! The result as ROS 2 expects it on /tf_static: base -> camera_link composed with the camera
//! driver's own camera_link -> ... -> optical chain when that is on /tf_static (so the
//! driver's transforms and ours form one tree), else base -> optical.

use drivers::msg::{Header, Time, TransformStamped};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

pub fn to_iso(t: &TransformStamped) -> Isometry3<f64> {
    let [x, y, z] = t.translation;
    let [qx, qy, qz, qw] = t.rotation;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_quaternion(Quaternion::new(qw, qx, qy, qz)),
    )
}

pub fn to_msg(t: &Isometry3<f64>, parent: &str, child: &str, stamp: Time) -> TransformStamped {
    let q = t.rotation.quaternion();
    TransformStamped {
        header: Header {
            stamp,
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        translation: [t.translation.x, t.translation.y, t.translation.z],
        rotation: [q.i, q.j, q.k, q.w],
    }
}

/// T_link_optical from a chain of static transforms ending at `optical`, if `link` is on it.
pub fn chain(statics: &[TransformStamped], link: &str, optical: &str) -> Option<Isometry3<f64>> {
    let mut t = Isometry3::identity();
    let mut frame = optical.to_string();
    for _ in 0..16 {
        if frame == link {
            return Some(t);
        }
        let up = statics.iter().find(|s| s.child_frame_id == frame)?;
        t = to_iso(up) * t;
        frame = up.header.frame_id.clone();
    }
    None
}

/// The transform to publish for `t_base_optical`.
pub fn result_transform(
    t_base_optical: &Isometry3<f64>,
    base: &str,
    optical: &str,
    camera_link: &str,
    statics: &[TransformStamped],
    stamp: Time,
) -> TransformStamped {
    match chain(statics, camera_link, optical) {
        Some(t_link_optical) if camera_link != optical => to_msg(
            &(t_base_optical * t_link_optical.inverse()),
            base,
            camera_link,
            stamp,
        ),
        _ => to_msg(t_base_optical, base, optical, stamp),
    }
}

/// REP-103: the optical frame (z forward, x right, y down) in a body frame (x forward, y left,
/// z up).
pub fn optical_in_body() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_quaternion(Quaternion::new(0.5, -0.5, 0.5, -0.5)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    #[test]
    fn composes_through_the_drivers_chain() {
        let opt = optical_in_body();
        // Optical z is body x.
        assert!((opt * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((opt * Vector3::x() + Vector3::y()).norm() < 1e-12);
        let link_color = Isometry3::translation(0.0, 0.015, 0.0);
        let statics = vec![
            to_msg(
                &link_color,
                "camera_link",
                "camera_color_frame",
                Time::default(),
            ),
            to_msg(
                &opt,
                "camera_color_frame",
                "camera_color_optical_frame",
                Time::default(),
            ),
        ];
        let t_base_opt = Isometry3::new(Vector3::new(1.0, 0.2, 0.5), Vector3::new(0.1, 2.0, -0.3));
        let r = result_transform(
            &t_base_opt,
            "base",
            "camera_color_optical_frame",
            "camera_link",
            &statics,
            Time::default(),
        );
        assert_eq!(r.child_frame_id, "camera_link");
        let back = to_iso(&r) * link_color * opt;
        let p = Point3::new(0.3, -0.2, 1.0);
        assert!((back * p - t_base_opt * p).norm() < 1e-9);
        // Without the driver's chain: base -> optical as it is.
        let r = result_transform(
            &t_base_opt,
            "base",
            "camera_color_optical_frame",
            "camera_link",
            &[],
            Time::default(),
        );
        assert_eq!(r.child_frame_id, "camera_color_optical_frame");
        assert!((to_iso(&r) * p - t_base_opt * p).norm() < 1e-9);
    }
}
