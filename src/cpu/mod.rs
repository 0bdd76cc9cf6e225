//! CPU twins of the GPU kernels: the test oracle and the backend where no GPU
//! adapter exists. One module per kernel, named as its shader.

pub mod depth_to_points;
