//! Gradients, normals, Phong shading through a lookup table, and depth cueing.
//!
//! - **Gradients**: central differences per axis, `(f(x+1) − f(x−1)) / 2` (zero on the
//!   volume's outer voxel layer, as in VolPack), with the voxel spacing applied (each component scaled by `d0 / spacing`, d0 the
//!   smallest spacing), so that for unit spacing and 8-bit data the magnitude is VolPack's
//!   and lies in 0..221.
//! - **Normals** are the normalised gradient, quantised to one of [`NORMAL_COUNT`] directions
//!   by an octahedral map (a 65 × 65 grid over the unfolded octahedron; odd, so that the axes and the equator are exact); index 0 is the zero
//!   normal (zero gradient), which shades to the ambient term only.
//! - **Shading** (VolPack's model): `I = A + Σ L·(D·n·l + S·(n·h)^E)` per channel, the normal
//!   turned to face the viewer (one material on both sides), `h = normalize(l + v)` with `l`
//!   toward the light and `v` toward the viewer; lights are directional and fixed in view
//!   coordinates, given as the direction the light travels (VolPack's convention). A table over the normal indices is rebuilt once per
//!   view; a voxel's colour is then `α'·(rgb ⊙ D[n] + S[n])`, with `D + S` clamped to 1.
//! - **Depth cueing**: colour times `T = front · exp(−density · depth)`, depth 0 at the front
//!   of the view window (view z = −0.5) and 1 at its back (view z = +0.5).

use glam::{DMat3, DVec3};

use crate::error::{Error, Result};

/// A directional light, fixed in eye space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// The direction the light travels (from the light toward the scene), in view coordinates:
    /// x right, y down the image, z into the screen — VolPack's convention, so that VolPack
    /// scenes carry over unchanged. Need not be normalised.
    pub direction: [f64; 3],
    /// Colour (intensity per channel), each in [0, 1] (larger brightens).
    pub color: [f64; 3],
}

/// Phong material coefficients.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    /// Ambient coefficient per channel.
    pub ambient: [f64; 3],
    /// Diffuse coefficient per channel.
    pub diffuse: [f64; 3],
    /// Specular coefficient per channel.
    pub specular: [f64; 3],
    /// Specular exponent.
    pub shininess: f64,
}

impl Default for Material {
    /// VolPack's defaults: ambient 0.1, diffuse 0.4, specular 0.5, shininess 10.
    fn default() -> Self {
        Material {
            ambient: [0.1; 3],
            diffuse: [0.4; 3],
            specular: [0.5; 3],
            shininess: 10.0,
        }
    }
}

/// Lights, one material, and the lighting mode.
#[derive(Clone, Debug, PartialEq)]
pub struct Lighting {
    /// Up to [`MAX_LIGHTS`] directional lights.
    pub lights: Vec<Light>,
    /// The material of every voxel.
    pub material: Material,
    /// Two-sided lighting: each light also shines from the opposite direction
    /// (`|n·l|`, VolPack's `VP_LIGHT_BOTH_SIDES`).
    pub two_sided: bool,
}

/// The most lights a scene may have.
pub const MAX_LIGHTS: usize = 6;

impl Lighting {
    /// Checks the lights and material for nonsense values.
    pub fn validate(&self) -> Result<()> {
        if self.lights.len() > MAX_LIGHTS {
            return Err(Error::invalid(format!(
                "{} lights given, at most {MAX_LIGHTS} are supported",
                self.lights.len()
            )));
        }
        for l in &self.lights {
            let d = DVec3::from(l.direction);
            if !d.is_finite() || d.length() == 0.0 {
                return Err(Error::invalid(
                    "light direction must be a finite non-zero vector",
                ));
            }
            if l.color.iter().any(|c| !c.is_finite() || *c < 0.0) {
                return Err(Error::invalid(
                    "light colour must be finite and non-negative",
                ));
            }
        }
        let m = &self.material;
        let coeffs = m.ambient.iter().chain(&m.diffuse).chain(&m.specular);
        if coeffs.clone().any(|c| !c.is_finite() || *c < 0.0)
            || !m.shininess.is_finite()
            || m.shininess < 0.0
        {
            return Err(Error::invalid(
                "material coefficients and shininess must be finite and non-negative",
            ));
        }
        Ok(())
    }
}

/// Fog parameters for depth cueing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthCue {
    /// Fog transparency at the front of the view window.
    pub front: f64,
    /// Fog density.
    pub density: f64,
}

impl DepthCue {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if !(self.front.is_finite() && self.front > 0.0 && self.density.is_finite()) {
            return Err(Error::invalid(
                "depth cue front must be positive and density finite",
            ));
        }
        Ok(())
    }
    /// The fog transparency at `depth`.
    pub fn factor(&self, depth: f64) -> f64 {
        self.front * (-self.density * depth).exp()
    }
}

/// Grid side of the octahedral normal map.
const GRID: usize = 65;
/// Number of normal indices, including index 0 for the zero normal.
pub const NORMAL_COUNT: usize = GRID * GRID + 1;

/// Gradient `g`'s direction on the octahedral map, both coordinates in [−1, 1] (None when
/// `g` is zero or not finite).
#[inline(always)]
fn octahedral(g: [f32; 3]) -> Option<(f32, f32)> {
    let s = g[0].abs() + g[1].abs() + g[2].abs();
    if s.is_nan() || s <= 1e-12 || !s.is_finite() {
        return None;
    }
    let (mut px, mut py) = (g[0] / s, g[1] / s);
    if g[2] < 0.0 {
        let (ax, ay) = (px.abs(), py.abs());
        px = (1.0 - ay).copysign(if px >= 0.0 { 1.0 } else { -1.0 });
        py = (1.0 - ax).copysign(if py >= 0.0 { 1.0 } else { -1.0 });
    }
    Some((px, py))
}

/// The normal index of gradient `g` (0 when `g` is zero or not finite).
pub fn normal_index(g: [f32; 3]) -> u16 {
    let Some((px, py)) = octahedral(g) else {
        return 0;
    };
    // Round half up of a value in [0, GRID − 1] by truncation (no libm round, no u64 cast).
    let q = |p: f32| {
        ((((p * 0.5 + 0.5) * (GRID - 1) as f32) + 0.5) as i32).clamp(0, GRID as i32 - 1) as usize
    };
    (1 + q(py) * GRID + q(px)) as u16
}

/// The four normal indices around gradient `g`'s direction on the octahedral map and their
/// bilinear weights, so that a table over the indices can be read smoothly in the direction
/// (normals per sample, whose directions vary continuously: rounding them to the nearest
/// index would add a noise no sampling rate removes). Index 0 with weight 1 when `g` is zero
/// or not finite.
#[inline]
pub(crate) fn normal_corners(g: [f32; 3]) -> ([u16; 4], [f32; 4]) {
    let Some((px, py)) = octahedral(g) else {
        return ([0; 4], [1.0, 0.0, 0.0, 0.0]);
    };
    let top = (GRID - 1) as f32;
    let cell = |p: f32| {
        let t = ((p * 0.5 + 0.5) * top).clamp(0.0, top);
        // t ≥ 0: truncation floors it; the last cell ends at the grid's last node.
        let i = (t as usize).min(GRID - 2);
        (i, t - i as f32)
    };
    let ((ix, fx), (iy, fy)) = (cell(px), cell(py));
    let at = |x: usize, y: usize| (1 + y * GRID + x) as u16;
    (
        [
            at(ix, iy),
            at(ix + 1, iy),
            at(ix, iy + 1),
            at(ix + 1, iy + 1),
        ],
        [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ],
    )
}

/// A shading table's entry read smoothly at gradient `g`'s direction
/// ([`normal_corners`]).
#[inline]
pub(crate) fn shade_at(entries: &[[[f32; 4]; 2]], g: [f32; 3]) -> [[f32; 4]; 2] {
    let (idx, w) = normal_corners(g);
    let mut out = [[0.0f32; 4]; 2];
    for (&i, &wt) in idx.iter().zip(&w) {
        let e = &entries[i as usize];
        for (o, e) in out.iter_mut().zip(e) {
            for (x, y) in o.iter_mut().zip(e) {
                *x += wt * y;
            }
        }
    }
    out
}

/// The unit normal an index stands for (zero for index 0).
pub fn normal_of(index: u16) -> [f64; 3] {
    if index == 0 || index as usize >= NORMAL_COUNT {
        return [0.0; 3];
    }
    let i = index as usize - 1;
    let (ix, iy) = (i % GRID, i / GRID);
    let mut px = ix as f64 / (GRID - 1) as f64 * 2.0 - 1.0;
    let mut py = iy as f64 / (GRID - 1) as f64 * 2.0 - 1.0;
    let z = 1.0 - px.abs() - py.abs();
    if z < 0.0 {
        let (ax, ay) = (px.abs(), py.abs());
        px = (1.0 - ay) * if px >= 0.0 { 1.0 } else { -1.0 };
        py = (1.0 - ax) * if py >= 0.0 { 1.0 } else { -1.0 };
    }
    let n = DVec3::new(px, py, z).normalize();
    n.to_array()
}

/// `x^n` by binary exponentiation, inlined (the `powi` intrinsic is a library call); as
/// [`entries`] does it lane by lane.
#[cfg(test)]
fn ipow(mut x: f64, mut n: u32) -> f64 {
    let mut r = 1.0;
    while n > 0 {
        if n & 1 == 1 {
            r *= x;
        }
        x *= x;
        n >>= 1;
    }
    r
}

/// Normals per lane-wise step of the shading table (`ShadeTable::new`).
const LANES: usize = 4;

/// The unit normal of every index ([`normal_of`]), computed once per process (and zeros past
/// the last).
fn unit_normals() -> &'static [[f64; 3]] {
    static TABLE: std::sync::OnceLock<Vec<[f64; 3]>> = std::sync::OnceLock::new();
    // Padded with zero normals to whole chunks of LANES (for `entries`).
    TABLE.get_or_init(|| {
        (0..NORMAL_COUNT.next_multiple_of(LANES))
            .map(|i| {
                if i < NORMAL_COUNT {
                    normal_of(i as u16)
                } else {
                    [0.0; 3]
                }
            })
            .collect()
    })
}

/// A light as the shading table uses it, in object space: the direction toward it, the half
/// vector, and its colour times the material's diffuse and specular colours.
type ViewLight = (DVec3, DVec3, [f64; 3], [f64; 3]);

/// What a view's shading table is computed from: the unit normals, the direction toward the
/// viewer and the lights in object space, and the material.
struct ViewShading<'a> {
    normals: &'a [[f64; 3]],
    v: DVec3,
    lights: Vec<ViewLight>,
    m: &'a Material,
    two_sided: bool,
    /// Integer exponents (VolPack's scenes use 10) by repeated multiplication, not libm pow.
    int_shininess: bool,
}

impl<'a> ViewShading<'a> {
    /// For object rotation `rotation` (object → eye).
    fn new(lighting: &'a Lighting, rotation: DMat3) -> ViewShading<'a> {
        let inv = rotation.transpose();
        // Toward the viewer: the viewer looks along view +z.
        let v = (inv * DVec3::NEG_Z).normalize();
        let m = &lighting.material;
        let lights = lighting
            .lights
            .iter()
            .map(|l| {
                // The direction toward the light is minus the travel direction.
                let ld = (inv * -DVec3::from(l.direction)).normalize();
                let h = (ld + v).normalize_or_zero();
                let c = l.color;
                let kd = [0, 1, 2].map(|ch| c[ch] * m.diffuse[ch]);
                let ks = [0, 1, 2].map(|ch| c[ch] * m.specular[ch]);
                (ld, h, kd, ks)
            })
            .collect();
        ViewShading {
            normals: unit_normals(),
            v,
            lights,
            m,
            two_sided: lighting.two_sided,
            int_shininess: m.shininess.fract() == 0.0 && m.shininess <= 1024.0,
        }
    }
}

/// `D` and `S` of normal `idx` for the first `C` channels (C = 1 for grey tables), one normal
/// at a time: the reference [`entries`] is tested against.
#[cfg(test)]
fn entry<const C: usize>(idx: usize, vs: &ViewShading) -> ([f32; C], [f32; C]) {
    let (normals, v, lights, m) = (vs.normals, vs.v, &vs.lights, vs.m);
    let (two_sided, int_shininess) = (vs.two_sided, vs.int_shininess);
    let mut d: [f64; C] = std::array::from_fn(|ch| m.ambient[ch]);
    let mut s = [0.0f64; C];
    if idx > 0 {
        let mut n = DVec3::from(normals[idx]);
        if n.dot(v) < 0.0 {
            n = -n;
        }
        for (l, h, kd, ks) in lights {
            let (nl, nh) = if two_sided {
                (n.dot(*l).abs(), n.dot(*h).abs())
            } else {
                (n.dot(*l).max(0.0), n.dot(*h).max(0.0))
            };
            let spec = if nh <= 0.0 {
                0.0
            } else if int_shininess {
                ipow(nh, m.shininess as u32)
            } else {
                nh.powf(m.shininess)
            };
            for ch in 0..C {
                d[ch] += kd[ch] * nl;
                s[ch] += ks[ch] * spec;
            }
        }
    }
    let dc = d.map(|x| x.clamp(0.0, 1.0));
    (
        dc.map(|x| x as f32),
        std::array::from_fn(|ch| s[ch].clamp(0.0, 1.0 - dc[ch]) as f32),
    )
}

/// `D` and `S` of normals `i0 .. i0 + LANES` for the first `C` channels (C = 1 for grey
/// tables), lane by lane: for each light `n·l` and `n·h` (n turned toward the viewer, clamped
/// at 0 or, two-sided, their absolute values), `D = ambient + Σ kd·n·l` and `S = Σ ks·(n·h)^e`,
/// `D` clamped to [0, 1] and `S` to [0, 1 − D]. Index 0 (no normal) is the ambient term
/// alone. Four normals at a time, the compiler keeps two lanes in each SSE register: half the
/// time of one normal at a time, the same operations in the same order (the same bits,
/// tested).
fn entries<const C: usize>(i0: usize, vs: &ViewShading) -> [([f32; C], [f32; C]); LANES] {
    let ViewShading {
        normals,
        v,
        ref lights,
        m,
        two_sided,
        int_shininess,
    } = *vs;
    #[inline(always)]
    fn lane(f: impl Fn(usize) -> f64) -> [f64; LANES] {
        std::array::from_fn(f)
    }
    let dot = |n: &[[f64; LANES]; 3], d: DVec3| {
        lane(|l| (n[0][l] * d.x) + (n[1][l] * d.y) + (n[2][l] * d.z))
    };
    let n0: [[f64; LANES]; 3] = std::array::from_fn(|c| lane(|l| normals[i0 + l][c]));
    // Toward the viewer: n or −n.
    let nv = dot(&n0, v);
    let n: [[f64; LANES]; 3] =
        std::array::from_fn(|c| lane(|l| if nv[l] < 0.0 { -n0[c][l] } else { n0[c][l] }));
    let mut d: [[f64; LANES]; C] = std::array::from_fn(|ch| [m.ambient[ch]; LANES]);
    let mut s = [[0.0f64; LANES]; C];
    for (l, h, kd, ks) in lights {
        let (nl, nh) = (dot(&n, *l), dot(&n, *h));
        let (nl, nh) = if two_sided {
            (nl.map(f64::abs), nh.map(f64::abs))
        } else {
            (nl.map(|x| x.max(0.0)), nh.map(|x| x.max(0.0)))
        };
        let pow = if int_shininess {
            // `ipow` lane by lane.
            let (mut r, mut x, mut e) = ([1.0f64; LANES], nh, m.shininess as u32);
            while e > 0 {
                if e & 1 == 1 {
                    r = lane(|q| r[q] * x[q]);
                }
                x = lane(|q| x[q] * x[q]);
                e >>= 1;
            }
            r
        } else {
            nh.map(|x| x.powf(m.shininess))
        };
        let spec = lane(|q| if nh[q] <= 0.0 { 0.0 } else { pow[q] });
        for ch in 0..C {
            d[ch] = lane(|q| d[ch][q] + kd[ch] * nl[q]);
            s[ch] = lane(|q| s[ch][q] + ks[ch] * spec[q]);
        }
    }
    std::array::from_fn(|q| {
        let (d, s) = if i0 + q == 0 {
            (m.ambient, [0.0; 3])
        } else {
            (
                std::array::from_fn(|ch| if ch < C { d[ch][q] } else { 0.0 }),
                std::array::from_fn(|ch| if ch < C { s[ch][q] } else { 0.0 }),
            )
        };
        let dc: [f64; C] = std::array::from_fn(|ch| d[ch].clamp(0.0, 1.0));
        (
            dc.map(|x| x as f32),
            std::array::from_fn(|ch| s[ch].clamp(0.0, 1.0 - dc[ch]) as f32),
        )
    })
}

/// Per-view shading table: for each normal index, the diffuse-plus-ambient factor `D` and the
/// specular term `S` per channel, as `[[D_r, D_g, D_b, 0], [S_r, S_g, S_b, 0]]`.
#[derive(Clone, Debug)]
#[doc(hidden)]
pub struct ShadeTable {
    /// One entry per normal index; for a grey table made from `grey` when first asked for
    /// (a grey scene's compositor reads only `grey`: a frame does not write the 135 KB).
    entries: std::sync::OnceLock<Vec<[[f32; 4]; 2]>>,
    /// For grey lights on a grey material, each entry's `[D, S]` (its first channel); else
    /// empty.
    grey: Vec<[f32; 2]>,
}

impl ShadeTable {
    /// The entries, one per normal index: `[[D_r, D_g, D_b, 0], [S_r, S_g, S_b, 0]]`.
    pub fn entries(&self) -> &[[[f32; 4]; 2]] {
        self.entries.get_or_init(|| {
            self.grey
                .iter()
                .map(|&[d, s]| [[d, d, d, 0.0], [s, s, s, 0.0]])
                .collect()
        })
    }

    /// Number of entries (normal indices), [`NORMAL_COUNT`].
    pub fn len(&self) -> usize {
        self.entries.get().map_or(self.grey.len(), Vec::len)
    }

    /// Never: a table has an entry per normal index (for clippy's `len_without_is_empty`).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// True when the table was built from grey lights on a grey material, so that every
    /// entry is grey (r = g = b).
    pub fn is_grey(&self) -> bool {
        !self.grey.is_empty()
    }

    /// For a grey table ([`ShadeTable::is_grey`]), each entry's `[D, S]`.
    pub fn grey_entries(&self) -> Option<&[[f32; 2]]> {
        self.is_grey().then_some(&self.grey[..])
    }

    /// Builds the table for object rotation `rotation` (object → eye).
    pub fn new(lighting: &Lighting, rotation: DMat3) -> ShadeTable {
        let vs = ViewShading::new(lighting, rotation);
        let m = vs.m;
        // Grey lights on a grey material: one channel computed, copied to the other two.
        let same = |c: &[f64; 3]| c[0] == c[1] && c[1] == c[2];
        let grey = same(&m.ambient) && vs.lights.iter().all(|(_, _, kd, ks)| same(kd) && same(ks));
        // Every normal's `D` and `S` (`C` channels) into `out`, LANES normals at a time, each
        // through `put`.
        fn fill<T: Send, const C: usize>(
            out: &mut [T],
            lanes: impl Fn(usize) -> [([f32; C], [f32; C]); LANES] + Sync,
            put: impl Fn(([f32; C], [f32; C])) -> T + Sync,
        ) {
            use rayon::prelude::*;
            out.par_chunks_mut(LANES)
                .with_min_len(256)
                .enumerate()
                .for_each(|(c, out)| {
                    for (o, e) in out.iter_mut().zip(lanes(c * LANES)) {
                        *o = put(e);
                    }
                });
        }
        if grey {
            let mut g = vec![[0.0f32; 2]; NORMAL_COUNT];
            fill::<_, 1>(&mut g, |i0| entries::<1>(i0, &vs), |([d], [s])| [d, s]);
            ShadeTable {
                entries: std::sync::OnceLock::new(),
                grey: g,
            }
        } else {
            let mut e = vec![[[0.0f32; 4]; 2]; NORMAL_COUNT];
            fill::<_, 3>(
                &mut e,
                |i0| entries::<3>(i0, &vs),
                |(d, s)| [[d[0], d[1], d[2], 0.0], [s[0], s[1], s[2], 0.0]],
            );
            ShadeTable {
                entries: e.into(),
                grey: Vec::new(),
            }
        }
    }
}

/// A view's shading split for one-pass shadows: per normal index, the entries of every
/// light but the shadow light (`base`, with the ambient term) and the shadow light's share
/// (`lit`, the full table's entries minus `base`'s), so that a sample the light reaches
/// unattenuated gets exactly the full table's colour, clamping included, and one in full
/// shadow the other lights' alone. Grey tables give the split in one channel without the
/// RGB entries being made.
#[derive(Debug)]
#[doc(hidden)]
pub struct ShadowShading {
    full: ShadeTable,
    others: ShadeTable,
    lit: std::sync::OnceLock<Vec<[[f32; 4]; 2]>>,
}

impl ShadowShading {
    /// The split of `lighting` for shadow light `light` (an index into its lights) under
    /// object rotation `rotation`.
    pub fn new(lighting: &Lighting, light: usize, rotation: DMat3) -> ShadowShading {
        let mut others = lighting.clone();
        others.lights.remove(light);
        ShadowShading {
            full: ShadeTable::new(lighting, rotation),
            others: ShadeTable::new(&others, rotation),
            lit: std::sync::OnceLock::new(),
        }
    }

    /// Number of entries (normal indices).
    pub fn len(&self) -> usize {
        self.full.len().min(self.others.len())
    }

    /// Never empty (for clippy's `len_without_is_empty`).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `[[D_r, D_g, D_b, 0], [S_r, S_g, S_b, 0]]` without the shadow light.
    pub fn base(&self) -> &[[[f32; 4]; 2]] {
        self.others.entries()
    }

    /// The shadow light's share of `D` and `S`.
    pub fn lit(&self) -> &[[[f32; 4]; 2]] {
        self.lit.get_or_init(|| {
            self.full
                .entries()
                .iter()
                .zip(self.base())
                .map(|(f, b)| std::array::from_fn(|r| std::array::from_fn(|c| f[r][c] - b[r][c])))
                .collect()
        })
    }

    /// For grey lights on a grey material, per normal `[D, S]` without the shadow light and
    /// the shadow light's `[D, S]`, in one entry; else none.
    pub fn grey(&self) -> Option<Vec<[f32; 4]>> {
        let (f, b) = (self.full.grey_entries()?, self.others.grey_entries()?);
        Some(
            f.iter()
                .zip(b)
                .map(|(f, b)| [b[0], b[1], f[0] - b[0], f[1] - b[1]])
                .collect(),
        )
    }
}

/// The gradient of voxel (x, y, z): central differences, each component scaled by
/// `scale[c] = d0 / spacing[c]`. Voxels on the volume's outer layer get a zero gradient, as in
/// VolPack (`vpScanlineNormals`): a volume that is dense up to its faces shows no surface
/// there under gradient-based classification, and matches VolPack's images.
#[inline]
pub(crate) fn gradient_at(
    dims: [usize; 3],
    scale: [f32; 3],
    value: &impl Fn(usize) -> f32,
    x: usize,
    y: usize,
    z: usize,
) -> [f32; 3] {
    let p = [x, y, z];
    if (0..3).any(|c| p[c] == 0 || p[c] + 1 >= dims[c]) {
        return [0.0; 3];
    }
    let stride = [1, dims[0], dims[0] * dims[1]];
    let i = x + stride[1] * y + stride[2] * z;
    let mut g = [0.0f32; 3];
    for c in 0..3 {
        g[c] = (value(i + stride[c]) - value(i - stride[c])) * 0.5 * scale[c];
    }
    g
}

/// Gradient component scales `d0 / spacing[c]`.
pub(crate) fn gradient_scale(spacing: [f64; 3]) -> [f32; 3] {
    let d0 = spacing[0].min(spacing[1]).min(spacing[2]);
    [
        (d0 / spacing[0]) as f32,
        (d0 / spacing[1]) as f32,
        (d0 / spacing[2]) as f32,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_normal_is_read_between_the_four_nodes_around_it() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut r = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        // The map's node spacing, 2·90°/64 of arc where it is finest; its cells are stretched
        // up to about twice that by the fold at the square's edges.
        let cell = (2.0 * 90.0f64 / 64.0).to_radians();
        for _ in 0..20_000 {
            let g = [r() as f32, r() as f32, r() as f32];
            let (idx, w) = normal_corners(g);
            assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{w:?}");
            assert!(w.iter().all(|&x| (0.0..=1.0).contains(&x)));
            let len = g.iter().map(|&c| c as f64 * c as f64).sum::<f64>().sqrt();
            let u: Vec<f64> = g.iter().map(|&c| c as f64 / len).collect();
            for (&i, &wt) in idx.iter().zip(&w) {
                if wt > 0.0 {
                    let n = normal_of(i);
                    let cos = (0..3).map(|c| n[c] * u[c]).sum::<f64>().clamp(-1.0, 1.0);
                    assert!(cos.acos() < 3.0 * cell, "{g:?}: node {i} {n:?}");
                }
            }
            // The node it rounds to carries the largest weight.
            let nearest = normal_index(g);
            let heaviest = idx[(0..4).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap()];
            let (a, b) = (normal_of(nearest), normal_of(heaviest));
            let cos = (0..3).map(|c| a[c] * b[c]).sum::<f64>().clamp(-1.0, 1.0);
            assert!(cos.acos() < 1e-6 || w.iter().filter(|&&x| x >= 0.25 - 1e-4).count() > 1);
        }
        // A node's own direction reads that node alone.
        for i in [1u16, 200, 2112, NORMAL_COUNT as u16 - 1] {
            let n = normal_of(i).map(|c| c as f32);
            let (idx, w) = normal_corners(n);
            let k = (0..4).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap();
            assert!(w[k] > 0.999, "{i}: {idx:?} {w:?}");
        }
        assert_eq!(normal_corners([0.0; 3]), ([0; 4], [1.0, 0.0, 0.0, 0.0]));
    }

    #[test]
    fn the_lane_wise_table_has_the_bits_of_the_normal_by_normal_one() {
        let rotation = DMat3::from_euler(glam::EulerRot::YXZ, 0.7, -0.4, 0.2);
        // Two grey lights (as in VolPack's example scene) on VolPack's default material.
        let grey = Lighting {
            lights: vec![
                Light {
                    direction: [0.3, -0.2, 1.0],
                    color: [0.8; 3],
                },
                Light {
                    direction: [-0.6, 0.5, 0.7],
                    color: [0.4; 3],
                },
            ],
            material: Material::default(),
            two_sided: false,
        };
        let mut colour = grey.clone();
        colour.material.diffuse = [0.9, 0.5, 0.2];
        colour.material.ambient = [0.1, 0.05, 0.0];
        let mut two = grey.clone();
        two.two_sided = true;
        let mut rough = colour.clone();
        rough.material.shininess = 7.5;
        let mut tables = 0;
        for l in [&grey, &colour, &two, &rough] {
            let t = ShadeTable::new(l, rotation);
            let vs = ViewShading::new(l, rotation);
            assert_eq!(t.len(), NORMAL_COUNT);
            assert_eq!(t.is_grey(), std::ptr::eq(l, &grey) || std::ptr::eq(l, &two));
            let bits = |x: [f32; 4]| x.map(f32::to_bits);
            for (i, e) in t.entries().iter().enumerate() {
                let (d, s) = entry::<3>(i, &vs);
                let want = [[d[0], d[1], d[2], 0.0], [s[0], s[1], s[2], 0.0]];
                assert_eq!(bits(e[0]), bits(want[0]), "normal {i}: D");
                assert_eq!(bits(e[1]), bits(want[1]), "normal {i}: S");
            }
            if let Some(g) = t.grey_entries() {
                for (i, e) in g.iter().enumerate() {
                    let ([d], [s]) = entry::<1>(i, &vs);
                    assert_eq!(e.map(f32::to_bits), [d, s].map(f32::to_bits), "normal {i}");
                }
            }
            // Not a table of zeros or of one value.
            let distinct: std::collections::BTreeSet<u32> =
                t.entries().iter().map(|e| e[0][0].to_bits()).collect();
            assert!(distinct.len() > 100);
            tables += 1;
        }
        assert_eq!(tables, 4);
    }
}
