//! The live cell: its settings and topics, the connection every live command uses, and the
//! simulated cell served over zenoh like a real one.

pub mod camera;
pub mod live;
pub mod ros_outputs;
pub mod settings;
pub mod sim_node;

pub use live::LiveCell;
pub use settings::{CellConfig, CellKind, Topics};
pub use sim_node::{SimCell, SimNode, TRUTH_KEY};
