//! SAC network parameter layout and initialisation (docs/MODEL.md §7).
//!
//! Actor: obs → 64 → 64 → (mean \[act], log_std \[act]), ReLU; twin critics
//! q1, q2: (obs, act) → 64 → 64 → 1, with target copies q1_target, q2_target;
//! the temperature `log_alpha` \[1]; with `sac.batch_norm`, each of the five
//! networks' input batch-norm running statistics `<net>.bn.running_mean` and
//! `<net>.bn.running_var` \[obs] (not trained; [`specs`]). Tensors carry candle-nn names
//! (`actor.l0.weight` [64, obs], weight = `[out, in]`), and both backends read
//! and write the same named tensors, kept in memory as the flat
//! [`batchsim_kernels::sac::State`] of the fused kernels.
//!
//! Initialisation is PyTorch's default for `nn.Linear` (CleanRL's nets):
//! weight and bias ~ U(−1/√fan_in, 1/√fan_in), drawn in tensor order from one
//! seeded xoshiro stream; targets start as copies; log α = ln(init_alpha).

use crate::rng::{purpose_stream, uniform_in};
use batchsim_kernels::batch_norm as bn;
pub use batchsim_kernels::sac::{Dims, State};
use std::ops::Range;

/// Which flat buffer of [`State`] a tensor lives in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Buf {
    Actor,
    Q,
    QTarget,
    LogAlpha,
    /// Batch-norm running statistics (`State::bn`).
    Bn,
}

/// One named tensor: its shape and where it lives in [`State`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorSpec {
    pub name: String,
    pub shape: Vec<usize>,
    pub buf: Buf,
    pub range: Range<usize>,
    /// Trained by an optimiser (has `adam.<name>.m` / `.v`).
    pub trainable: bool,
}

/// Every tensor of a state with or without input batch norm: the
/// parameters of [`tensor_specs`], then the running statistics.
pub fn specs(d: Dims, batch_norm: bool) -> Vec<TensorSpec> {
    let mut out = tensor_specs(d);
    if batch_norm {
        for (net, name) in bn::NET_NAMES.iter().enumerate() {
            for (stat, range) in [
                ("running_mean", bn::mean_range(net, d.obs)),
                ("running_var", bn::var_range(net, d.obs)),
            ] {
                out.push(TensorSpec {
                    name: format!("{name}.bn.{stat}"),
                    shape: vec![d.obs],
                    buf: Buf::Bn,
                    range,
                    trainable: false,
                });
            }
        }
    }
    out
}

/// Every tensor of `s` ([`specs`] for its shape and batch norm).
pub fn specs_of(s: &State) -> Vec<TensorSpec> {
    specs(s.dims, s.batch_norm())
}

/// Every parameter tensor in checkpoint order (no batch-norm statistics).
pub fn tensor_specs(d: Dims) -> Vec<TensorSpec> {
    let mut out = Vec::new();
    let mut push = |name: String, shape: Vec<usize>, buf: Buf, range: Range<usize>| {
        let trainable = buf != Buf::QTarget;
        out.push(TensorSpec {
            name,
            shape,
            buf,
            range,
            trainable,
        });
    };
    let a = d.actor();
    for l in 0..2 {
        let (i, o) = a.layer(l);
        push(format!("actor.l{l}.weight"), vec![o, i], Buf::Actor, a.w(l));
        push(format!("actor.l{l}.bias"), vec![o], Buf::Actor, a.b(l));
    }
    // The head layer [2·act, h] holds mean rows then log_std rows.
    let (h, act) = (d.hidden, d.act);
    let (w, b) = (a.w(2), a.b(2));
    push(
        "actor.mean.weight".into(),
        vec![act, h],
        Buf::Actor,
        w.start..w.start + act * h,
    );
    push(
        "actor.mean.bias".into(),
        vec![act],
        Buf::Actor,
        b.start..b.start + act,
    );
    push(
        "actor.log_std.weight".into(),
        vec![act, h],
        Buf::Actor,
        w.start + act * h..w.end,
    );
    push(
        "actor.log_std.bias".into(),
        vec![act],
        Buf::Actor,
        b.start + act..b.end,
    );
    let c = d.critic();
    let nc = c.len();
    for (net, buf, k) in [
        ("q1", Buf::Q, 0),
        ("q2", Buf::Q, 1),
        ("q1_target", Buf::QTarget, 0),
        ("q2_target", Buf::QTarget, 1),
    ] {
        let off = k * nc;
        for l in 0..3 {
            let (i, o) = c.layer(l);
            let (w, b) = (c.w(l), c.b(l));
            push(
                format!("{net}.l{l}.weight"),
                vec![o, i],
                buf,
                off + w.start..off + w.end,
            );
            push(
                format!("{net}.l{l}.bias"),
                vec![o],
                buf,
                off + b.start..off + b.end,
            );
        }
    }
    push("log_alpha".into(), vec![1], Buf::LogAlpha, 0..1);
    out
}

/// The parameter slice of `spec` in `s`.
pub fn param<'a>(s: &'a State, spec: &TensorSpec) -> &'a [f32] {
    match spec.buf {
        Buf::Actor => &s.actor[spec.range.clone()],
        Buf::Q => &s.q[spec.range.clone()],
        Buf::QTarget => &s.q_target[spec.range.clone()],
        Buf::LogAlpha => std::slice::from_ref(&s.log_alpha),
        Buf::Bn => &s.bn[spec.range.clone()],
    }
}

/// The mutable parameter slice of `spec` in `s`.
pub fn param_mut<'a>(s: &'a mut State, spec: &TensorSpec) -> &'a mut [f32] {
    match spec.buf {
        Buf::Actor => &mut s.actor[spec.range.clone()],
        Buf::Q => &mut s.q[spec.range.clone()],
        Buf::QTarget => &mut s.q_target[spec.range.clone()],
        Buf::LogAlpha => std::slice::from_mut(&mut s.log_alpha),
        Buf::Bn => &mut s.bn[spec.range.clone()],
    }
}

/// Adam moments `(m, v)` of a trainable `spec` in `s`.
pub fn moments_mut<'a>(s: &'a mut State, spec: &TensorSpec) -> (&'a mut [f32], &'a mut [f32]) {
    let r = spec.range.clone();
    match spec.buf {
        Buf::Actor => (&mut s.actor_m[r.clone()], &mut s.actor_v[r]),
        Buf::Q => (&mut s.q_m[r.clone()], &mut s.q_v[r]),
        Buf::LogAlpha => (
            std::slice::from_mut(&mut s.alpha_m),
            std::slice::from_mut(&mut s.alpha_v),
        ),
        Buf::QTarget | Buf::Bn => panic!("{} has no optimiser state", spec.name),
    }
}

/// Fresh parameters: PyTorch-default Linear init from `seed`, targets copied,
/// log α = ln(init_alpha), zero Adam state.
pub fn init_state(d: Dims, seed: u64, init_alpha: f64) -> State {
    let mut s = State::zeros(d);
    let mut rng = purpose_stream(seed, crate::rng::tag::NET_INIT);
    for spec in tensor_specs(d) {
        if spec.buf != Buf::Actor && spec.buf != Buf::Q {
            continue;
        }
        let fan_in = *spec.shape.last().expect("shape") as f64;
        let fan_in = if spec.shape.len() == 1 {
            // A bias: fan_in of its weight, i.e. the layer input width.
            bias_fan_in(d, &spec.name) as f64
        } else {
            fan_in
        };
        let bound = 1.0 / fan_in.sqrt();
        for v in param_mut(&mut s, &spec) {
            *v = uniform_in(&mut rng, -bound, bound) as f32;
        }
    }
    s.q_target.copy_from_slice(&s.q);
    s.log_alpha = init_alpha.ln() as f32;
    s
}

fn bias_fan_in(d: Dims, name: &str) -> usize {
    if name.contains(".l0.") {
        if name.starts_with("actor") {
            d.obs
        } else {
            d.obs + d.act
        }
    } else {
        d.hidden
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_cover_every_parameter_once() {
        let d = Dims {
            obs: 12,
            act: 2,
            hidden: 64,
        };
        let s = State::zeros(d);
        let specs = tensor_specs(d);
        for (buf, len) in [
            (Buf::Actor, s.actor.len()),
            (Buf::Q, s.q.len()),
            (Buf::QTarget, s.q_target.len()),
        ] {
            let mut seen = vec![0u8; len];
            for sp in specs.iter().filter(|sp| sp.buf == buf) {
                assert_eq!(
                    sp.range.len(),
                    sp.shape.iter().product::<usize>(),
                    "{}",
                    sp.name
                );
                seen[sp.range.clone()].iter_mut().for_each(|x| *x += 1);
            }
            assert!(seen.iter().all(|&x| x == 1), "{buf:?}");
        }
        let names: Vec<_> = specs.iter().map(|s| s.name.as_str()).collect();
        assert!(names.contains(&"actor.l0.weight") && names.contains(&"q2_target.l2.bias"));
        assert_eq!(
            specs
                .iter()
                .find(|s| s.name == "actor.l0.weight")
                .unwrap()
                .shape,
            vec![64, 12]
        );
    }

    #[test]
    fn init_bounds_and_targets() {
        let d = Dims {
            obs: 12,
            act: 2,
            hidden: 64,
        };
        let s = init_state(d, 3, 1.0);
        assert_eq!(s.q, s.q_target);
        let b = 1.0 / 12f32.sqrt();
        let w0 = &s.actor[d.actor().w(0)];
        assert!(w0.iter().all(|v| v.abs() <= b) && w0.iter().any(|v| v.abs() > 0.8 * b));
        assert_eq!(init_state(d, 3, 1.0), s);
        assert_ne!(init_state(d, 4, 1.0).actor, s.actor);
    }

    #[test]
    fn batch_norm_specs_cover_the_running_statistics_once() {
        let d = Dims {
            obs: 12,
            act: 2,
            hidden: 64,
        };
        assert_eq!(specs(d, false), tensor_specs(d));
        let s = State::zeros(d).with_batch_norm();
        let all = specs_of(&s);
        let mut seen = vec![0u8; s.bn.len()];
        for sp in all.iter().filter(|sp| sp.buf == Buf::Bn) {
            assert!(!sp.trainable && sp.shape == [12], "{}", sp.name);
            seen[sp.range.clone()].iter_mut().for_each(|x| *x += 1);
        }
        assert!(seen.iter().all(|&x| x == 1));
        let names: Vec<_> = all.iter().map(|s| s.name.as_str()).collect();
        assert!(
            names.contains(&"actor.bn.running_mean") && names.contains(&"q2_target.bn.running_var")
        );
        assert_eq!(all.len(), tensor_specs(d).len() + 10);
    }
}
