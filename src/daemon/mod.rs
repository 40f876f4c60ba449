//! `hydra daemon`: publishes the current calibration, then every few seconds checks it on
//! live frames (the robot's expected surface at the current joint state, and the static
//! background of a reference frame), decides robustly whether the camera moved, and
//! recalibrates as the config allows: at once, once the robot has been idle, or only on
//! request; with motion forbidden, from the configurations the robot passes through on its
//! own. Status on a zenoh key, a trigger key for requests, systemd notify and watchdog,
//! restart-safe state on disk, SIGTERM stops motion first. A camera on a link
//! (`[camera] mount = "link:<name>"`) is checked against the scene it saw from earlier rest
//! poses through the stored T_link_camera (`scene`), and recalibrated by an eye-in-hand
//! session or from the robot's own rest poses.

pub mod check;
pub mod drift;
pub mod held;
pub mod monitor;
pub mod operators;
pub mod scene;
pub mod service;
pub mod settings;
pub mod status;
pub mod still;
pub mod systemd;

pub use check::Checker;
pub use service::{run, DaemonSections};
pub use settings::{DaemonConfig, Policy};
pub use status::{DaemonState, Status};
