//! Helpers shared by the integration tests.
#![allow(dead_code)]

use shearwarp::{Light, Lighting, Material, Samples, TransferFunction, Volume};

/// A small deterministic xorshift generator, so failures reproduce.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        self.0 = x;
        x
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }
    pub fn usize(&mut self, lo: usize, hi: usize) -> usize {
        lo + (self.next_u64() % (hi - lo + 1) as u64) as usize
    }
}

/// A u8 volume from a function of the voxel coordinates.
pub fn volume_u8(dims: [usize; 3], f: impl Fn(usize, usize, usize) -> u8) -> Volume {
    let mut v = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                v.push(f(x, y, z));
            }
        }
    }
    Volume::new(dims, [1.0; 3], Samples::U8(v.into())).unwrap()
}

/// A translucent blue-to-gold transfer function over 0..255 (empty below 60).
pub fn blue_gold() -> TransferFunction {
    TransferFunction::new(
        vec![(0.0, 0.0), (60.0, 0.0), (200.0, 0.6), (255.0, 0.9)],
        vec![(0.0, [0.2, 0.4, 1.0]), (255.0, [1.0, 0.9, 0.3])],
    )
    .unwrap()
}

/// One white light travelling along (0.3, 0.2, 1), the default material, one-sided.
pub fn one_light() -> Lighting {
    Lighting {
        lights: vec![Light {
            direction: [0.3, 0.2, 1.0],
            color: [1.0; 3],
        }],
        material: Material::default(),
        two_sided: false,
    }
}
