//! Pre-integrated classification (Engel, Kraus and Ertl 2001): the transfer function applied
//! to the scalar field between two samples, not to the voxels before interpolation.
//!
//! Along a segment of length `d` (unit distances) over which the interpolated scalar runs
//! linearly from `front` to `back`, the extinction is `τ(s) = −ln(1 − α(s))` per unit
//! distance (α the transfer function's opacity for a unit distance, so that a constant value
//! gives the classic opacity correction `1 − (1 − α)^d`). The segment's opacity is
//! `1 − exp(−d · τ̄)` with `τ̄` the mean of τ over `[front, back]`, and its colour the
//! extinction-weighted mean of the transfer function's colour over the same range. Both means
//! come from two integral tables over the value range (∫τ and ∫c·τ), so a segment costs a few
//! table reads, a division and an exponential whatever its range or length, and a new
//! transfer function costs one pass over the tables. The colour ignores attenuation within the segment (the usual integral-table
//! approximation); for a segment whose value does not change, both are exact.
//!
//! A gradient-opacity factor `g` scales the unit opacity, `1 − (1 − g·ᾱ)^d` with
//! `ᾱ = 1 − exp(−τ̄)`: for a constant value the classic 2D classification's corrected opacity.

use crate::transfer::TransferFunction;

/// Nodes of the integral tables over the value range.
const NODES: usize = 4097;
/// The largest unit opacity the extinction is taken at (opacity 1 has infinite extinction).
const MAX_ALPHA: f64 = 1.0 - 1e-9;

/// Integral tables of a transfer function over a value range, for pre-integrated segments,
/// with the transfer function's unit opacity and colour at the same nodes.
#[derive(Clone, Debug)]
pub struct PreIntegration {
    tf: TransferFunction,
    lo: f64,
    hi: f64,
    /// Nodes per value unit.
    inv_h: f64,
    /// ∫τ from `lo` to each node.
    tau: Vec<f64>,
    /// ∫c·τ from `lo` to each node.
    color: Vec<[f64; 3]>,
    /// The transfer function's unit opacity and colour at each node.
    alpha: Vec<f64>,
    rgb: Vec<[f64; 3]>,
    /// Per node, how many nodes up to and including it have opacity.
    seen: Vec<u32>,
}

/// Extinction per unit distance of a unit opacity.
fn extinction(alpha: f64) -> f64 {
    -(-alpha.clamp(0.0, MAX_ALPHA)).ln_1p()
}

/// Table `t` at node position `x` (linear between nodes).
#[inline(always)]
fn at(t: &[f64], x: f64) -> f64 {
    let i = (x as usize).min(NODES - 2);
    let f = x - i as f64;
    t[i] + f * (t[i + 1] - t[i])
}

/// [`at`] for a table of colours.
#[inline(always)]
fn at3(t: &[[f64; 3]], x: f64) -> [f64; 3] {
    let i = (x as usize).min(NODES - 2);
    let f = x - i as f64;
    let (a, b) = (t[i], t[i + 1]);
    [
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        a[2] + f * (b[2] - a[2]),
    ]
}

impl PreIntegration {
    /// The tables of `tf`'s opacity and colour over `[lo, hi]` (values outside are clamped
    /// to it).
    pub fn new(tf: &TransferFunction, lo: f64, hi: f64) -> PreIntegration {
        let hi = if hi > lo { hi } else { lo + 1.0 };
        let h = (hi - lo) / (NODES - 1) as f64;
        let (alpha, rgb): (Vec<f64>, Vec<[f64; 3]>) = (0..NODES)
            .map(|i| {
                let v = lo + h * i as f64;
                (tf.opacity(v), tf.color(v))
            })
            .unzip();
        let weighted = |i: usize| {
            let (t, c) = (extinction(alpha[i]), rgb[i]);
            (t, [c[0] * t, c[1] * t, c[2] * t])
        };
        let mut tau = Vec::with_capacity(NODES);
        let mut color = Vec::with_capacity(NODES);
        let (mut t_sum, mut c_sum) = (0.0, [0.0f64; 3]);
        let mut prev = weighted(0);
        tau.push(0.0);
        color.push([0.0; 3]);
        for i in 1..NODES {
            let next = weighted(i);
            // The trapezoid rule: exact for the piecewise-linear interpolant of the nodes.
            t_sum += 0.5 * h * (prev.0 + next.0);
            for (c, (a, b)) in c_sum.iter_mut().zip(prev.1.iter().zip(next.1)) {
                *c += 0.5 * h * (a + b);
            }
            tau.push(t_sum);
            color.push(c_sum);
            prev = next;
        }
        let mut count = 0u32;
        let seen = alpha
            .iter()
            .map(|&a| {
                count += u32::from(a > 0.0);
                count
            })
            .collect();
        PreIntegration {
            tf: tf.clone(),
            lo,
            hi,
            inv_h: 1.0 / h,
            tau,
            color,
            alpha,
            rgb,
            seen,
        }
    }

    /// Value `v`'s position in nodes (clamped to the range).
    #[inline(always)]
    fn node(&self, v: f64) -> f64 {
        (v.clamp(self.lo, self.hi) - self.lo) * self.inv_h
    }

    /// The mean extinction and straight colour of the segment between node positions `xa`
    /// and `xb` (more than a hundredth of a node apart), from the integral tables.
    #[inline(always)]
    fn span_extinction(&self, xa: f64, xb: f64) -> (f64, [f64; 3]) {
        let dt = at(&self.tau, xb) - at(&self.tau, xa);
        let mean_tau = dt / ((xb - xa) / self.inv_h);
        let c = if dt.abs() > 1e-300 {
            let (ca, cb) = (at3(&self.color, xa), at3(&self.color, xb));
            let r = 1.0 / dt;
            [
                (cb[0] - ca[0]) * r,
                (cb[1] - ca[1]) * r,
                (cb[2] - ca[2]) * r,
            ]
        } else {
            at3(&self.rgb, 0.5 * (xa + xb))
        };
        (mean_tau, c)
    }

    /// The unit opacity and straight colour of the segment between node positions `xa` and
    /// `xb` (more than a hundredth of a node apart).
    #[inline(always)]
    fn span(&self, xa: f64, xb: f64) -> (f64, [f64; 3]) {
        let (mean_tau, c) = self.span_extinction(xa, xb);
        (-(-mean_tau).exp_m1(), c)
    }

    /// The unit opacity `ᾱ` and straight colour of the segment from value `front` to value
    /// `back`: the transfer function's own where the two are within a hundredth of a node.
    pub fn segment(&self, front: f64, back: f64) -> (f64, [f64; 3]) {
        let (xa, xb) = (self.node(front), self.node(back));
        if (xb - xa).abs() <= 0.01 {
            let v = 0.5 * (front.clamp(self.lo, self.hi) + back.clamp(self.lo, self.hi));
            return (self.tf.opacity(v), self.tf.color(v));
        }
        self.span(xa, xb)
    }

    /// Premultiplied RGBA of a segment of length `d` unit distances from `front` to `back`,
    /// its unit opacity scaled by the gradient factor `g` (1 without a gradient ramp).
    pub fn rgba(&self, front: f64, back: f64, d: f64, g: f64) -> [f64; 4] {
        let (unit, c) = self.segment(front, back);
        let a = crate::transfer::correct_opacity(g * unit, d);
        [c[0] * a, c[1] * a, c[2] * a, a]
    }

    /// [`PreIntegration::rgba`] as the renderers read it: a point (front and back within a
    /// hundredth of a node) from the nodes rather than from the transfer function's control
    /// points, so that the shear-warp compositor and the ray caster sample the one model.
    /// Without a gradient factor (`g` = 1) a segment's opacity is `1 − exp(−d·τ̄)` from the
    /// mean extinction directly: one exponential, where going through the unit opacity and
    /// its correction takes three.
    #[inline(always)]
    pub fn segment_rgba(&self, front: f32, back: f32, length: f64, g: f32) -> [f32; 4] {
        self.segment_rgba_at(self.nodes(front, back), length, g)
    }

    /// Values `front` and `back` as positions in the tables, for the `…_at` methods (which
    /// a caller asking of one segment both whether it is transparent and its colour can
    /// then share).
    #[inline(always)]
    pub fn nodes(&self, front: f32, back: f32) -> (f64, f64) {
        (self.node(front as f64), self.node(back as f64))
    }

    /// [`PreIntegration::segment_rgba`] of the segment at positions `(xa, xb)`
    /// ([`PreIntegration::nodes`]).
    #[inline(always)]
    pub fn segment_rgba_at(&self, (xa, xb): (f64, f64), length: f64, g: f32) -> [f32; 4] {
        if g <= 0.0 {
            return [0.0; 4];
        }
        let (a, c) = if (xb - xa).abs() <= 0.01 {
            let xm = (0.5 * (xa + xb)).min((NODES - 1) as f64);
            let unit = at(&self.alpha, xm);
            let a = crate::transfer::correct_opacity(g as f64 * unit, length);
            (a, at3(&self.rgb, xm))
        } else if g >= 1.0 {
            let (mean_tau, c) = self.span_extinction(xa, xb);
            (-(-length * mean_tau).exp_m1(), c)
        } else {
            let (unit, c) = self.span(xa, xb);
            (crate::transfer::correct_opacity(g as f64 * unit, length), c)
        };
        [
            (c[0] * a) as f32,
            (c[1] * a) as f32,
            (c[2] * a) as f32,
            a as f32,
        ]
    }

    /// True when every segment between values in `[a, b]` (either order) is transparent: the
    /// transfer function has no opacity at the nodes around them.
    #[inline(always)]
    pub fn transparent(&self, a: f32, b: f32) -> bool {
        self.transparent_at(self.nodes(a, b))
    }

    /// [`PreIntegration::transparent`] of the values at positions `(xa, xb)`
    /// ([`PreIntegration::nodes`]).
    #[inline(always)]
    pub fn transparent_at(&self, (xa, xb): (f64, f64)) -> bool {
        let (xa, xb) = (xa.min(xb), xa.max(xb));
        let (i0, i1) = (xa as usize, (xb as usize + 1).min(NODES - 1));
        let before = if i0 == 0 { 0 } else { self.seen[i0 - 1] };
        self.seen[i1] == before
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transfer::correct_opacity;

    fn tf(opacity: Vec<(f64, f64)>) -> TransferFunction {
        TransferFunction::new(
            opacity,
            vec![(0.0, [0.2, 0.4, 1.0]), (255.0, [1.0, 0.5, 0.0])],
        )
        .unwrap()
    }

    #[test]
    fn a_constant_value_gives_the_classic_corrected_opacity() {
        let t = tf(vec![(0.0, 0.0), (100.0, 0.3), (255.0, 0.9)]);
        let p = PreIntegration::new(&t, 0.0, 255.0);
        for v in [0.0, 17.5, 100.0, 200.25, 255.0] {
            for d in [0.25, 1.0, 1.7] {
                let got = p.rgba(v, v, d, 1.0);
                let a = correct_opacity(t.opacity(v), d);
                let c = t.color(v);
                let want = [c[0] * a, c[1] * a, c[2] * a, a];
                for k in 0..4 {
                    assert!(
                        (got[k] - want[k]).abs() < 1e-12,
                        "{v} {d}: {got:?} {want:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_constant_transfer_function_ignores_the_values() {
        let t = TransferFunction::new(vec![(0.0, 0.4), (255.0, 0.4)], vec![(0.0, [0.3, 0.6, 0.9])])
            .unwrap();
        let p = PreIntegration::new(&t, 0.0, 255.0);
        let want = correct_opacity(0.4, 0.8);
        for (a, b) in [(0.0, 255.0), (12.0, 13.0), (250.0, 3.0)] {
            let got = p.rgba(a, b, 0.8, 1.0);
            assert!((got[3] - want).abs() < 1e-9, "{got:?}");
            assert!((got[1] - 0.6 * want).abs() < 1e-9, "{got:?}");
        }
    }

    #[test]
    fn a_step_crossed_between_samples_counts_its_share_of_the_segment() {
        // Opacity 0 below 100, α above: a segment from 0 to 200 spends half its length above
        // the step, so its opacity is that of half the length at α.
        let t = tf(vec![(0.0, 0.0), (99.999, 0.0), (100.0, 0.6), (255.0, 0.6)]);
        let p = PreIntegration::new(&t, 0.0, 255.0);
        for d in [0.5, 1.0, 2.0] {
            let want = correct_opacity(0.6, 0.5 * d);
            for (a, b) in [(0.0, 200.0), (200.0, 0.0)] {
                let got = p.rgba(a, b, d, 1.0)[3];
                assert!((got - want).abs() < 2e-4, "{d}: {got} against {want}");
            }
        }
        // Both ends below the step: nothing, however close the step.
        assert_eq!(p.rgba(10.0, 99.0, 1.0, 1.0)[3], 0.0);
        // The classic samples see either nothing or all of it; the segment sees its share, to
        // the tables' resolution (the step is spread over one node, 1/4096 of the range).
        let mid = p.rgba(99.0, 101.0, 1.0, 1.0)[3];
        assert!((mid - correct_opacity(0.6, 0.5)).abs() < 1e-2, "{mid}");
        assert!(p.rgba(99.0, 99.9, 1.0, 1.0)[3] == 0.0 && p.rgba(100.1, 101.0, 1.0, 1.0)[3] > 0.59);
    }

    #[test]
    fn the_gradient_factor_scales_the_unit_opacity() {
        let t = tf(vec![(0.0, 0.5), (255.0, 0.5)]);
        let p = PreIntegration::new(&t, 0.0, 255.0);
        let got = p.rgba(40.0, 90.0, 1.5, 0.25)[3];
        assert!((got - correct_opacity(0.125, 1.5)).abs() < 1e-9);
        assert_eq!(p.rgba(40.0, 90.0, 1.5, 0.0)[3], 0.0);
    }
}
