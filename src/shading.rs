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

/// The normal index of gradient `g` (0 when `g` is zero or not finite).
pub fn normal_index(g: [f32; 3]) -> u16 {
    let s = g[0].abs() + g[1].abs() + g[2].abs();
    if s.is_nan() || s <= 1e-12 || !s.is_finite() {
        return 0;
    }
    let (mut px, mut py) = (g[0] / s, g[1] / s);
    if g[2] < 0.0 {
        let (ax, ay) = (px.abs(), py.abs());
        px = (1.0 - ay).copysign(if px >= 0.0 { 1.0 } else { -1.0 });
        py = (1.0 - ax).copysign(if py >= 0.0 { 1.0 } else { -1.0 });
    }
    // Round half up of a value in [0, GRID − 1] by truncation (no libm round, no u64 cast).
    let q = |p: f32| {
        ((((p * 0.5 + 0.5) * (GRID - 1) as f32) + 0.5) as i32).clamp(0, GRID as i32 - 1) as usize
    };
    (1 + q(py) * GRID + q(px)) as u16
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

/// `x^n` by binary exponentiation, inlined (the `powi` intrinsic is a library call).
#[inline]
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

/// The unit normal of every index ([`normal_of`]), computed once per process.
fn unit_normals() -> &'static [[f64; 3]] {
    static TABLE: std::sync::OnceLock<Vec<[f64; 3]>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| (0..NORMAL_COUNT).map(|i| normal_of(i as u16)).collect())
}

/// Per-view shading table: for each normal index, the diffuse-plus-ambient factor `D` and the
/// specular term `S` per channel, as `[[D_r, D_g, D_b, 0], [S_r, S_g, S_b, 0]]`.
#[derive(Clone, Debug)]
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
        let inv = rotation.transpose();
        // Toward the viewer: the viewer looks along view +z.
        let v = (inv * DVec3::NEG_Z).normalize();
        let lights: Vec<(DVec3, DVec3, [f64; 3])> = lighting
            .lights
            .iter()
            .map(|l| {
                // The direction toward the light is minus the travel direction.
                let ld = (inv * -DVec3::from(l.direction)).normalize();
                let h = (ld + v).normalize_or_zero();
                (ld, h, l.color)
            })
            .collect();
        let m = &lighting.material;
        // Per light: direction toward it, half vector, and colour times the material.
        let lights: Vec<(DVec3, DVec3, [f64; 3], [f64; 3])> = lights
            .iter()
            .map(|&(l, h, c)| {
                let kd = [0, 1, 2].map(|ch| c[ch] * m.diffuse[ch]);
                let ks = [0, 1, 2].map(|ch| c[ch] * m.specular[ch]);
                (l, h, kd, ks)
            })
            .collect();
        // Integer exponents (VolPack's scenes use 10) by repeated multiplication, not libm pow.
        let int_shininess = m.shininess.fract() == 0.0 && m.shininess <= 1024.0;
        let normals = unit_normals();
        // Grey lights on a grey material: one channel computed, copied to the other two.
        let same = |c: &[f64; 3]| c[0] == c[1] && c[1] == c[2];
        let grey = same(&m.ambient) && lights.iter().all(|(_, _, kd, ks)| same(kd) && same(ks));
        // `D` and `S` of normal `idx` for the first `C` channels (C = 1 for grey tables).
        fn entry<const C: usize>(
            idx: usize,
            normals: &[[f64; 3]],
            v: DVec3,
            lights: &[(DVec3, DVec3, [f64; 3], [f64; 3])],
            m: &crate::shading::Material,
            two_sided: bool,
            int_shininess: bool,
        ) -> ([f32; C], [f32; C]) {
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
        let two = lighting.two_sided;
        use rayon::prelude::*;
        let idx = (0..NORMAL_COUNT).into_par_iter().with_min_len(1024);
        if grey {
            let g: Vec<[f32; 2]> = idx
                .map(|i| {
                    let ([d], [s]) = entry::<1>(i, normals, v, &lights, m, two, int_shininess);
                    [d, s]
                })
                .collect();
            ShadeTable {
                entries: std::sync::OnceLock::new(),
                grey: g,
            }
        } else {
            ShadeTable {
                entries: idx
                    .map(|i| {
                        let (d, s) = entry::<3>(i, normals, v, &lights, m, two, int_shininess);
                        [[d[0], d[1], d[2], 0.0], [s[0], s[1], s[2], 0.0]]
                    })
                    .collect::<Vec<_>>()
                    .into(),
                grey: Vec::new(),
            }
        }
    }
}

/// The gradient of voxel (x, y, z): central differences, each component scaled by
/// `scale[c] = d0 / spacing[c]`. Voxels on the volume's outer layer get a zero gradient, as in
/// VolPack (`vpScanlineNormals`): a volume that is dense up to its faces shows no surface
/// there under gradient-based classification, and matches VolPack's images.
#[inline]
pub fn gradient_at(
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
pub fn gradient_scale(spacing: [f64; 3]) -> [f32; 3] {
    let d0 = spacing[0].min(spacing[1]).min(spacing[2]);
    [
        (d0 / spacing[0]) as f32,
        (d0 / spacing[1]) as f32,
        (d0 / spacing[2]) as f32,
    ]
}
