//! Integration tests, one binary (the crate graph links once): one module per area, shared
//! helpers in `util`.

mod util;

mod cameras;
mod eye_in_hand;
mod inputs;
mod layering;
mod live;
mod offline;
mod robot;
mod robots;
mod sam2;
mod security;
mod sim;
mod trust;
mod zenoh;
