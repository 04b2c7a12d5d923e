//! The networks, in burn: one model code for every backend (flex on a CPU, wgpu on a GPU).
//! A-PointNet, ABIP and the critic build on the tensors made here.

mod input;

pub use input::CloudTensors;
