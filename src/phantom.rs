//! Standard test volumes, computed on the cube (−1, 1)³ at voxel centres
//! `x = −1 + (2i + 1)/n`.
//!
//! - Marschner-Lobb (Marschner & Lobb 1994): `ρ = (1 − sin(πz/2) + α(1 + ρ_r(√(x²+y²)))) /
//!   (2(1 + α))`, `ρ_r(r) = cos(2π f_M cos(πr/2))`, with f_M = 6 and α = 0.25; values in [0, 1].
//! - Shepp-Logan 3D head phantom, the ten ellipsoids of Kak & Slaney's table (values 0 to 2).
//! - A sphere of radius 0.75 and a slab |z| ≤ 0.5, value 1 inside, with a one-voxel linear edge.

use crate::error::{Error, Result};
use crate::volume::{SampleType, Samples, Volume};

/// The phantoms.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phantom {
    /// Marschner-Lobb, f_M = 6, α = 0.25.
    MarschnerLobb,
    /// Kak & Slaney's 3D Shepp-Logan head.
    SheppLogan,
    /// A sphere of radius 0.75.
    Sphere,
    /// A slab |z| ≤ 0.5.
    Slab,
}

impl Phantom {
    /// Parses `marschner-lobb` (`ml`), `shepp-logan`, `sphere` or `slab`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "marschner-lobb" | "ml" => Ok(Phantom::MarschnerLobb),
            "shepp-logan" | "sl" => Ok(Phantom::SheppLogan),
            "sphere" => Ok(Phantom::Sphere),
            "slab" => Ok(Phantom::Slab),
            _ => Err(Error::invalid(format!(
                "unknown phantom '{s}' (marschner-lobb, shepp-logan, sphere, slab)"
            ))),
        }
    }
    /// The largest value the phantom takes (for scaling to integer types).
    pub fn max_value(self) -> f64 {
        match self {
            Phantom::SheppLogan => 2.0,
            _ => 1.0,
        }
    }
    /// The phantom's value at (x, y, z) in (−1, 1)³; `h` is the voxel size (for edges).
    pub fn value(self, x: f64, y: f64, z: f64, h: f64) -> f64 {
        use std::f64::consts::PI;
        let edge = |d: f64| (0.5 - d / h).clamp(0.0, 1.0);
        match self {
            Phantom::MarschnerLobb => {
                let (fm, a) = (6.0, 0.25);
                let r = (x * x + y * y).sqrt();
                let rho_r = (2.0 * PI * fm * (PI * r / 2.0).cos()).cos();
                (1.0 - (PI * z / 2.0).sin() + a * (1.0 + rho_r)) / (2.0 * (1.0 + a))
            }
            Phantom::Sphere => edge((x * x + y * y + z * z).sqrt() - 0.75),
            Phantom::Slab => edge(z.abs() - 0.5),
            Phantom::SheppLogan => SHEPP_LOGAN
                .iter()
                .filter(|e| {
                    let (s, c) = e[6].to_radians().sin_cos();
                    let (dx, dy, dz) = (x - e[3], y - e[4], z - e[5]);
                    let (rx, ry) = (c * dx + s * dy, -s * dx + c * dy);
                    (rx / e[0]).powi(2) + (ry / e[1]).powi(2) + (dz / e[2]).powi(2) <= 1.0
                })
                .map(|e| e[7])
                .sum(),
        }
    }

    /// An `n × n × n` volume of the phantom in `t` (integer types scale [0, max] to the full
    /// range).
    pub fn volume(self, n: usize, t: SampleType) -> Result<Volume> {
        if n == 0 || n > 2048 {
            return Err(Error::invalid(format!(
                "phantom size {n} must be in 1..=2048"
            )));
        }
        let h = 2.0 / n as f64;
        let c = |i: usize| -1.0 + (2 * i + 1) as f64 / n as f64;
        let mut vals = Vec::with_capacity(n * n * n);
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    vals.push(self.value(c(i), c(j), c(k), h));
                }
            }
        }
        let m = self.max_value();
        let q = |v: f64, top: f64| (v / m * top).round().clamp(0.0, top);
        let samples = match t {
            SampleType::U8 => Samples::U8(vals.iter().map(|&v| q(v, 255.0) as u8).collect()),
            SampleType::U16 => Samples::U16(vals.iter().map(|&v| q(v, 65535.0) as u16).collect()),
            SampleType::I16 => Samples::I16(vals.iter().map(|&v| q(v, 32767.0) as i16).collect()),
            SampleType::F32 => Samples::F32(vals.iter().map(|&v| v as f32).collect()),
        };
        Volume::new([n, n, n], [1.0; 3], samples)
    }
}

/// Kak & Slaney's 3D Shepp-Logan ellipsoids: half-axes a, b, c; centre x0, y0, z0; rotation
/// about z in degrees; density.
const SHEPP_LOGAN: [[f64; 8]; 10] = [
    [0.69, 0.92, 0.9, 0.0, 0.0, 0.0, 0.0, 2.0],
    [0.6624, 0.874, 0.88, 0.0, 0.0, 0.0, 0.0, -0.98],
    [0.41, 0.16, 0.21, -0.22, 0.0, -0.25, 108.0, -0.02],
    [0.31, 0.11, 0.22, 0.22, 0.0, -0.25, 72.0, -0.02],
    [0.21, 0.25, 0.5, 0.0, 0.35, -0.25, 0.0, 0.02],
    [0.046, 0.046, 0.046, 0.0, 0.1, -0.25, 0.0, 0.02],
    [0.046, 0.023, 0.02, -0.08, -0.65, -0.25, 0.0, 0.01],
    [0.046, 0.023, 0.02, 0.06, -0.65, -0.25, 90.0, 0.01],
    [0.056, 0.04, 0.1, 0.06, -0.105, 0.625, 90.0, 0.02],
    [0.056, 0.056, 0.1, 0.0, 0.1, 0.625, 0.0, -0.02],
];
