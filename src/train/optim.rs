//! Optimisers with PyTorch semantics and the learning-rate schedule.
//!
//! * SGD (`torch.optim.SGD`, dampening 0, no Nesterov): `g += wd p`; `buf = mu buf + g` (`buf = g`
//!   on the first step); `p -= lr buf`.
//! * Adam (`torch.optim.Adam`, weight decay as L2 added to the gradient): `g += wd p`;
//!   `m = b1 m + (1 - b1) g`; `v = b2 v + (1 - b2) g^2`; `p -= lr (m / (1 - b1^t)) /
//!   (sqrt(v / (1 - b2^t)) + eps)`.
//!
//! Weight decay applies to every parameter (BatchNorm and bias included), as a single PyTorch
//! parameter group does. The schedule: `lr(step) = base * gamma^(step / every) * warm-up` with a
//! linear warm-up from `1 / warmup` to 1 over the first `warmup` steps.

use serde::{Deserialize, Serialize};

use super::params::ParamSet;

/// Which optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// Adam (the authors' final model).
    #[default]
    Adam,
    /// SGD with momentum (the authors' ablations).
    Sgd,
}

/// Optimiser and schedule settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimConfig {
    /// Adam or SGD.
    pub kind: OptimizerKind,
    /// Base learning rate.
    pub lr: f32,
    /// L2 weight decay.
    pub weight_decay: f32,
    /// SGD momentum.
    pub momentum: f32,
    /// Adam betas.
    pub betas: (f32, f32),
    /// Adam eps.
    pub eps: f32,
    /// Multiply the learning rate by `gamma` every `step_every` steps (0 = never).
    pub step_every: u64,
    /// Step decay factor.
    pub gamma: f32,
    /// Linear warm-up steps (0 = none).
    pub warmup: u64,
}

impl Default for OptimConfig {
    /// Adam, lr 1e-3, weight decay 1e-4, no decay schedule, no warm-up.
    fn default() -> Self {
        Self {
            kind: OptimizerKind::Adam,
            lr: 1e-3,
            weight_decay: 1e-4,
            momentum: 0.9,
            betas: (0.9, 0.999),
            eps: 1e-8,
            step_every: 0,
            gamma: 0.8,
            warmup: 0,
        }
    }
}

impl OptimConfig {
    /// Learning rate of step `step` (0-based).
    pub fn lr_at(&self, step: u64) -> f32 {
        let mut lr = self.lr;
        if let Some(k) = step.checked_div(self.step_every) {
            lr *= self.gamma.powi(k as i32);
        }
        if self.warmup > 0 && step < self.warmup {
            lr *= (step + 1) as f32 / self.warmup as f32;
        }
        lr
    }
}

/// Optimiser state: one or two moment vectors per parameter and the step count.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimizer {
    /// Settings.
    pub cfg: OptimConfig,
    /// Steps taken.
    pub t: u64,
    /// SGD momentum buffers or Adam first moments.
    pub m: Vec<Vec<f32>>,
    /// Adam second moments (empty for SGD).
    pub v: Vec<Vec<f32>>,
}

impl Optimizer {
    /// Zero state for `params`.
    pub fn new(cfg: OptimConfig, params: &ParamSet) -> Self {
        let zeros = || params.values.iter().map(|p| vec![0.0; p.len()]).collect();
        let v = match cfg.kind {
            OptimizerKind::Adam => zeros(),
            OptimizerKind::Sgd => Vec::new(),
        };
        Self {
            cfg,
            t: 0,
            m: zeros(),
            v,
        }
    }

    /// One update of every parameter from its gradient, at learning rate `lr`.
    pub fn step(&mut self, params: &mut ParamSet, lr: f32) {
        self.t += 1;
        let wd = self.cfg.weight_decay;
        match self.cfg.kind {
            OptimizerKind::Sgd => {
                let mu = self.cfg.momentum;
                let first = self.t == 1;
                for ((p, g), b) in params.values.iter_mut().zip(&params.grads).zip(&mut self.m) {
                    for ((pv, gv), bv) in p.iter_mut().zip(g).zip(b.iter_mut()) {
                        let d = gv + wd * *pv;
                        *bv = if first { d } else { mu * *bv + d };
                        *pv -= lr * *bv;
                    }
                }
            }
            OptimizerKind::Adam => {
                let (b1, b2) = self.cfg.betas;
                let bc1 = 1.0 - (b1 as f64).powi(self.t as i32);
                let bc2 = 1.0 - (b2 as f64).powi(self.t as i32);
                let step_size = (lr as f64 / bc1) as f32;
                let bc2_sqrt = bc2.sqrt() as f32;
                let eps = self.cfg.eps;
                for (((p, g), m), v) in params
                    .values
                    .iter_mut()
                    .zip(&params.grads)
                    .zip(&mut self.m)
                    .zip(&mut self.v)
                {
                    for (((pv, gv), mv), vv) in
                        p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut())
                    {
                        let d = gv + wd * *pv;
                        *mv = b1 * *mv + (1.0 - b1) * d;
                        *vv = b2 * *vv + (1.0 - b2) * d * d;
                        *pv -= step_size * *mv / (vv.sqrt() / bc2_sqrt + eps);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_param(x: f32) -> ParamSet {
        let mut ps = ParamSet::default();
        ps.add("p", &[1], vec![x], true);
        ps
    }

    #[test]
    fn sgd_matches_pytorch_by_hand() {
        // p = 1, grad 0.5 each step, lr 0.1, mu 0.9, wd 0.1:
        // step 1: d = 0.6, buf = 0.6, p = 0.94; step 2: d = 0.594, buf = 1.134, p = 0.8266.
        let mut ps = one_param(1.0);
        let cfg = OptimConfig {
            kind: OptimizerKind::Sgd,
            weight_decay: 0.1,
            ..OptimConfig::default()
        };
        let mut opt = Optimizer::new(cfg, &ps);
        for _ in 0..2 {
            ps.grads[0][0] = 0.5;
            opt.step(&mut ps, 0.1);
        }
        assert!(
            (ps.values[0][0] - 0.8266).abs() < 1e-6,
            "{}",
            ps.values[0][0]
        );
    }

    #[test]
    fn adam_first_step_is_lr_times_sign() {
        let mut ps = one_param(1.0);
        let cfg = OptimConfig {
            weight_decay: 0.0,
            ..OptimConfig::default()
        };
        let mut opt = Optimizer::new(cfg, &ps);
        ps.grads[0][0] = -3.0;
        opt.step(&mut ps, 0.01);
        assert!((ps.values[0][0] - 1.01).abs() < 1e-6);
        // Second step with grad 1: m = 0.9 * -0.3 + 0.1 = -0.17; v = 0.999*0.009 + 0.001 = 0.009991.
        ps.grads[0][0] = 1.0;
        opt.step(&mut ps, 0.01);
        let m = -0.17f64 / (1.0 - 0.81);
        let v = 0.009991f64 / (1.0 - 0.998001);
        let want = 1.01 - 0.01 * m / (v.sqrt() + 1e-8);
        assert!((ps.values[0][0] as f64 - want).abs() < 1e-5);
    }

    #[test]
    fn schedule_steps_and_warms_up() {
        let cfg = OptimConfig {
            lr: 1.0,
            step_every: 10,
            gamma: 0.5,
            warmup: 4,
            ..OptimConfig::default()
        };
        assert_eq!(cfg.lr_at(0), 0.25);
        assert_eq!(cfg.lr_at(3), 1.0);
        assert_eq!(cfg.lr_at(9), 1.0);
        assert_eq!(cfg.lr_at(10), 0.5);
        assert_eq!(cfg.lr_at(25), 0.25);
    }
}
