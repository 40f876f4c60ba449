//! The simulated cell: rendered depth, exact masks and colour of a URDF robot seen by a
//! virtual camera, with sensor models after the paper's cameras; the built-in default behind
//! the README's main command and the ground truth behind the benchmark.

pub mod bench;
pub mod cameras_bench;
pub mod cell;
pub mod devices;
pub mod eye_in_hand_bench;
pub mod gate_bench;
pub mod job;
pub mod motion_bench;
pub mod protocol;
pub mod record;
pub mod scene;
pub mod scene_bench;
pub mod sensor;

pub use cell::{Cell, SimConfig};
