//! The trainer's parameters and BatchNorm running statistics, by the authors' `state_dict` names
//! and PyTorch shapes (so a checkpoint is the model file's tensors), with their gradients.

use crate::util::rng::Rng;

/// Indices of one BatchNorm: `gamma`, `beta` (parameters) and running mean / var (buffers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BnIdx {
    /// `<prefix>.weight`.
    pub gamma: usize,
    /// `<prefix>.bias`.
    pub beta: usize,
    /// `<prefix>.running_mean`.
    pub mean: usize,
    /// `<prefix>.running_var`.
    pub var: usize,
}

/// Trainable tensors and buffers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParamSet {
    /// Parameter names (PyTorch `state_dict` keys).
    pub names: Vec<String>,
    /// PyTorch shapes.
    pub shapes: Vec<Vec<usize>>,
    /// Values, row-major.
    pub values: Vec<Vec<f32>>,
    /// Gradients (same sizes as `values`).
    pub grads: Vec<Vec<f32>>,
    /// Whether weight decay applies (conv weights yes; BatchNorm and biases no).
    pub decay: Vec<bool>,
    /// Buffer names (running statistics).
    pub buf_names: Vec<String>,
    /// Buffer values.
    pub buffers: Vec<Vec<f32>>,
}

impl ParamSet {
    /// Add a parameter with values drawn uniformly in `[-bound, bound]`.
    pub fn add_uniform(
        &mut self,
        name: &str,
        shape: &[usize],
        bound: f32,
        decay: bool,
        rng: &mut Rng,
    ) -> usize {
        let n: usize = shape.iter().product();
        let v = (0..n).map(|_| rng.range_f32(-bound, bound)).collect();
        self.add(name, shape, v, decay)
    }

    /// Add a parameter with given values.
    pub fn add(&mut self, name: &str, shape: &[usize], values: Vec<f32>, decay: bool) -> usize {
        self.names.push(name.to_string());
        self.shapes.push(shape.to_vec());
        self.grads.push(vec![0.0; values.len()]);
        self.values.push(values);
        self.decay.push(decay);
        self.values.len() - 1
    }

    /// A conv weight `[cout, cin, k, k]` with PyTorch's default init (kaiming-uniform with
    /// `a = sqrt(5)`: bound `1 / sqrt(fan_in)`).
    pub fn add_conv(
        &mut self,
        name: &str,
        cout: usize,
        cin: usize,
        k: usize,
        rng: &mut Rng,
    ) -> usize {
        let bound = 1.0 / ((cin * k * k) as f32).sqrt();
        self.add_uniform(name, &[cout, cin, k, k], bound, true, rng)
    }

    /// A BatchNorm of `c` channels under `prefix` (gamma 1, beta 0, running mean 0, var 1).
    pub fn add_bn(&mut self, prefix: &str, c: usize) -> BnIdx {
        let gamma = self.add(&format!("{prefix}.weight"), &[c], vec![1.0; c], false);
        let beta = self.add(&format!("{prefix}.bias"), &[c], vec![0.0; c], false);
        self.buf_names.push(format!("{prefix}.running_mean"));
        self.buffers.push(vec![0.0; c]);
        self.buf_names.push(format!("{prefix}.running_var"));
        self.buffers.push(vec![1.0; c]);
        let n = self.buffers.len();
        BnIdx {
            gamma,
            beta,
            mean: n - 2,
            var: n - 1,
        }
    }

    /// Set every gradient to zero.
    pub fn zero_grad(&mut self) {
        self.grads.iter_mut().for_each(|g| g.fill(0.0));
    }

    /// Number of trainable scalars.
    pub fn count(&self) -> usize {
        self.values.iter().map(Vec::len).sum()
    }

    /// Index of a parameter by name.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}
