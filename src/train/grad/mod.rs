//! Backward passes of the head's layers, each checked against central finite differences in its
//! unit tests. Activations are batched NHWC tensors stored as row-major `[rows, channels]`
//! matrices (rows = batch x height x width); weights keep PyTorch's layout so the trainer's
//! parameters are the tensors the checkpoint stores.

#[cfg(test)]
pub mod check;
pub mod conv;
pub mod gemm;
pub mod norm;
pub mod pool;
pub mod sim;
