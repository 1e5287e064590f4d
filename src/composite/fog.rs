//! Depth cueing's per-pixel fog factor, applied once after the last slice.

use super::pixel::Px;
use crate::shading::DepthCue;

/// The per-pixel part of the fog factor, `front·exp(−ρ(du·u + dv·v + d0 + dk·k0))`, as a row
/// factor times a column factor, each from its own `exp` (no product chain along the row);
/// applied only inside the content box, where the pixels can be non-zero.
pub(super) struct Fog {
    /// `ρ`, `front·exp(−ρ(d0 + dk·k0))` and `dv`.
    pub(super) density: f64,
    pub(super) front: f64,
    pub(super) dv: f64,
    /// Rows `[v_lo, v_hi)` and first column of the content box.
    pub(super) rows: (usize, usize),
    pub(super) u_lo: usize,
    /// `exp(−ρ·du·u)` for the box's columns.
    pub(super) columns: Vec<f64>,
}

impl Fog {
    pub(super) fn new(d: DepthCue, dcoef: [f64; 4], k0: f64, bounds: [usize; 4]) -> Fog {
        let [du, dv, dk, d0] = dcoef;
        let [u_lo, u_hi, v_lo, v_hi] = bounds;
        Fog {
            density: d.density,
            front: d.front * (-d.density * (d0 + dk * k0)).exp(),
            dv,
            rows: (v_lo, v_hi),
            u_lo,
            columns: (u_lo..u_hi)
                .map(|u| (-d.density * du * u as f64).exp())
                .collect(),
        }
    }

    /// Scales the colour of the band of rows starting at intermediate row `v0`.
    pub(super) fn apply<P: Px>(&self, band: &mut [P], w: usize, v0: usize) {
        let rows = band.len() / w;
        for v in self.rows.0.max(v0)..self.rows.1.min(v0 + rows) {
            let fac = self.front * (-self.density * self.dv * v as f64).exp();
            let row = &mut band[(v - v0) * w + self.u_lo..][..self.columns.len()];
            for (px, c) in row.iter_mut().zip(&self.columns) {
                px.scale_colour((fac * c) as f32);
            }
        }
    }
}
