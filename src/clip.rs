//! Cutting parts of the volume away at render time: a crop box and clip planes.
//!
//! A cut decides, voxel by voxel, which classified voxels a render keeps; the others count as
//! transparent, exactly as the empty space outside the volume does. So a crop renders the
//! cropped volume (the kept voxels are blended with nothing beyond the cut, as the volume's
//! own faces are), and a clip plane never mixes a voxel's colour with a data value it does
//! not have: no fringe of another material at the cut, as clipping the scalar data before
//! classification would give. The cut is applied to the run-length encoding's spans, not to
//! the classification: moving a plane costs one frame, never a reclassification. Normals
//! and gradient-opacity are the data's own on both sides of the cut.
//!
//! Per voxel scanline (fixed row and slice), a box and half-spaces keep one interval of
//! voxels: [`VoxelClip::interval`] gives it, and [`VoxelClip::keeps`] is the same test for
//! one voxel (the ray caster's). Both are exact integer arithmetic on the planes quantised to
//! 2^-24 voxel, so that they agree on every voxel, whichever axis the scanlines run along.

use crate::error::{Error, Result};

/// The most clip planes a render takes.
pub const MAX_CLIP_PLANES: usize = 6;

/// One end of a crop range: a voxel index or a distance in millimetres from the first voxel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bound {
    /// A voxel index.
    Voxel(f64),
    /// Millimetres along the axis from the first voxel's centre (voxel i lies at i × spacing).
    Mm(f64),
}

impl Bound {
    /// The bound as a (fractional) voxel index on an axis of spacing `sp`.
    fn voxels(self, sp: f64) -> f64 {
        match self {
            Bound::Voxel(v) => v,
            Bound::Mm(mm) => mm / sp,
        }
    }

    /// Parses `12` (voxels) or `12mm`/`12.5 mm` (millimetres).
    pub fn parse(s: &str) -> Result<Bound> {
        let s = s.trim();
        let (num, mm) = match s.strip_suffix("mm") {
            Some(n) => (n.trim(), true),
            None => (s, false),
        };
        let v: f64 = num.parse().map_err(|_| {
            Error::invalid(format!(
                "crop bound '{s}' is not a number of voxels or millimetres (e.g. 40 or 62.5mm)"
            ))
        })?;
        if !v.is_finite() {
            return Err(Error::invalid(format!("crop bound '{s}' is not finite")));
        }
        Ok(if mm { Bound::Mm(v) } else { Bound::Voxel(v) })
    }
}

/// A crop box along the volume's axes: per axis, the voxels `lo ≤ i < hi` are kept (a
/// missing bound is the volume's end).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Crop {
    /// `[lo, hi]` per axis (x, y, z).
    pub ranges: [[Option<Bound>; 2]; 3],
}

impl Crop {
    /// Parses `X0:X1,Y0:Y1,Z0:Z1`: each bound a voxel index or millimetres (`40mm`), either
    /// end of a range may be left out (`:` keeps the whole axis, `40:` from voxel 40 on).
    pub fn parse(s: &str) -> Result<Crop> {
        let parts: Vec<&str> = s.split(',').collect();
        if parts.len() != 3 {
            return Err(Error::invalid(format!(
                "crop '{s}' is not X0:X1,Y0:Y1,Z0:Z1 (three ranges, e.g. 20:108,:,10:70 or \
                 0:120mm,:,:)"
            )));
        }
        let mut crop = Crop::default();
        for (c, part) in parts.iter().enumerate() {
            let (lo, hi) = part.split_once(':').ok_or_else(|| {
                Error::invalid(format!(
                    "crop range '{part}' is not LO:HI (either may be left out, e.g. 20:108 or :)"
                ))
            })?;
            let bound = |b: &str| -> Result<Option<Bound>> {
                if b.trim().is_empty() {
                    Ok(None)
                } else {
                    Bound::parse(b).map(Some)
                }
            };
            crop.ranges[c] = [bound(lo)?, bound(hi)?];
        }
        Ok(crop)
    }
}

/// A clip plane: keeps the points `p` with `normal · p ≥ offset`, the half-space the normal
/// points into. `p` is in millimetres along the volume's axes, from the centre of its voxel
/// grid (voxel i of n at `(i − (n − 1)/2) × spacing`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClipPlane {
    /// The normal (any non-zero length; the plane is `normal · p = offset`).
    pub normal: [f64; 3],
    /// The plane's offset, in millimetres times the normal's length.
    pub offset: f64,
}

impl ClipPlane {
    /// Parses `NX,NY,NZ,D`.
    pub fn parse(s: &str) -> Result<ClipPlane> {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| {
                Error::invalid(format!(
                    "clip plane '{s}' is not NX,NY,NZ,D (four numbers, e.g. 0,0,1,0 keeps the \
                     upper half)"
                ))
            })?;
        if v.len() != 4 {
            return Err(Error::invalid(format!(
                "clip plane '{s}' has {} numbers, not four (NX,NY,NZ,D)",
                v.len()
            )));
        }
        let p = ClipPlane {
            normal: [v[0], v[1], v[2]],
            offset: v[3],
        };
        p.validate()?;
        Ok(p)
    }

    pub(crate) fn validate(&self) -> Result<()> {
        let [x, y, z] = self.normal;
        if !(self.normal.iter().all(|c| c.is_finite()) && self.offset.is_finite()) {
            return Err(Error::invalid("clip plane numbers must be finite"));
        }
        if x * x + y * y + z * z == 0.0 {
            return Err(Error::invalid("a clip plane's normal must not be zero"));
        }
        Ok(())
    }
}

/// What a render cuts away: a crop box and up to [`MAX_CLIP_PLANES`] clip planes (see the
/// module documentation). The default keeps everything.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Clip {
    /// The crop box, if any.
    pub crop: Option<Crop>,
    /// The clip planes; a voxel is kept when every plane keeps it.
    pub planes: Vec<ClipPlane>,
}

impl Clip {
    /// True when nothing is cut away.
    pub fn is_none(&self) -> bool {
        self.crop.is_none() && self.planes.is_empty()
    }

    /// Checks the planes (finite, non-zero normals, at most [`MAX_CLIP_PLANES`]).
    pub fn validate(&self) -> Result<()> {
        if self.planes.len() > MAX_CLIP_PLANES {
            return Err(Error::invalid(format!(
                "{} clip planes, at most {MAX_CLIP_PLANES}",
                self.planes.len()
            )));
        }
        self.planes.iter().try_for_each(ClipPlane::validate)
    }

    /// The cut for a volume of `dims` voxels at `spacing`, in voxel indices; `None` when
    /// nothing is cut away. An error when the crop box keeps no voxel.
    pub fn voxels(&self, dims: [usize; 3], spacing: [f64; 3]) -> Result<Option<VoxelClip>> {
        if self.is_none() {
            return Ok(None);
        }
        self.validate()?;
        let mut lo = [0i64; 3];
        let mut hi = dims.map(|n| n as i64);
        if let Some(crop) = &self.crop {
            const AXES: [&str; 3] = ["x", "y", "z"];
            for c in 0..3 {
                let [a, b] = crop.ranges[c];
                let n = dims[c] as f64;
                // Kept: a ≤ i < b, the bounds clamped to the volume.
                if let Some(a) = a {
                    lo[c] = a.voxels(spacing[c]).clamp(0.0, n).ceil() as i64;
                }
                if let Some(b) = b {
                    hi[c] = b.voxels(spacing[c]).clamp(0.0, n).ceil() as i64;
                }
                if lo[c] >= hi[c] {
                    return Err(Error::invalid(format!(
                        "the crop keeps no voxel along {} (voxels {}..{} of {}), nothing to \
                         render",
                        AXES[c], lo[c], hi[c], dims[c]
                    )));
                }
            }
        }
        if !self.planes.is_empty() && dims.iter().any(|&n| n as f64 >= LIMIT / 2.0) {
            return Err(Error::invalid(format!(
                "clip planes work on volumes below {} voxels a side",
                LIMIT / 2.0
            )));
        }
        // n · ((i − (d − 1)/2) · sp) ≥ offset, as a · i ≥ b over voxel indices, scaled so
        // that max |a_c| = 1 and then to integers of PLANE_ONE: the test is exact integer
        // arithmetic (|a_c| ≤ 2^24, indices below 2^24, so every sum stays below 2^50), and a
        // scanline's interval an exact integer division, the same voxels whatever the axis.
        let planes = self
            .planes
            .iter()
            .map(|p| {
                let a: [f64; 3] = std::array::from_fn(|c| p.normal[c] * spacing[c]);
                let m = a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                let a = a.map(|x| x / m);
                let b = p.offset / m
                    + (0..3)
                        .map(|c| a[c] * (dims[c] as f64 - 1.0) / 2.0)
                        .sum::<f64>();
                // Beyond ±2^25 voxels a plane keeps all or nothing of any volume.
                let b = b.clamp(-LIMIT, LIMIT);
                let q = |x: f64| (x * PLANE_ONE).round() as i64;
                ([q(a[0]), q(a[1]), q(a[2])], q(b))
            })
            .collect();
        Ok(Some(VoxelClip { lo, hi, planes }))
    }
}

/// A plane's coefficients are integers in units of 2^-24.
const PLANE_ONE: f64 = (1u64 << 24) as f64;
/// The largest plane offset kept, in voxels.
const LIMIT: f64 = (1u64 << 25) as f64;

/// A [`Clip`] resolved for one volume: the crop box in voxel indices and the planes as
/// `a · i ≥ b` over voxel indices `i`, in integers.
#[derive(Clone, Debug, PartialEq)]
pub struct VoxelClip {
    lo: [i64; 3],
    hi: [i64; 3],
    planes: Vec<([i64; 3], i64)>,
}

impl VoxelClip {
    /// Whether voxel (x, y, z) is kept.
    #[inline]
    pub fn keeps(&self, p: [i64; 3]) -> bool {
        (0..3).all(|c| self.lo[c] <= p[c] && p[c] < self.hi[c])
            && self
                .planes
                .iter()
                .all(|(a, b)| a[0] * p[0] + a[1] * p[1] + a[2] * p[2] >= *b)
    }

    /// The crop box's voxels `[lo, hi)` along volume axis `c`.
    pub fn crop_range(&self, c: usize) -> (usize, usize) {
        (self.lo[c] as usize, self.hi[c] as usize)
    }

    /// The voxels `[lo, hi)` kept of the scanline along i at row j of slice k, for principal
    /// axis `axis` (i, j, k the volume's axes `axis + 1`, `axis + 2`, `axis`, modulo 3);
    /// `lo ≥ hi` when none is. Exactly the voxels [`VoxelClip::keeps`] keeps.
    #[inline]
    pub fn interval(&self, axis: usize, j: usize, k: usize) -> (usize, usize) {
        let (ci, cj, ck) = ((axis + 1) % 3, (axis + 2) % 3, axis);
        let (j, k) = (j as i64, k as i64);
        if j < self.lo[cj] || j >= self.hi[cj] || k < self.lo[ck] || k >= self.hi[ck] {
            return (0, 0);
        }
        let (mut lo, mut hi) = (self.lo[ci], self.hi[ci]);
        for (a, b) in &self.planes {
            // a_i · i ≥ rest.
            let (ai, rest) = (a[ci], b - a[cj] * j - a[ck] * k);
            match ai.signum() {
                // i ≥ ⌈rest / a_i⌉.
                1 => lo = lo.max(-((-rest).div_euclid(ai))),
                // i ≤ ⌊rest / a_i⌋ = ⌊−rest / −a_i⌋.
                -1 => hi = hi.min((-rest).div_euclid(-ai) + 1),
                _ if rest > 0 => return (0, 0),
                _ => {}
            }
        }
        if lo >= hi {
            return (0, 0);
        }
        (lo as usize, hi as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scanline_interval_is_the_per_voxel_test() {
        let clip = Clip {
            crop: Some(Crop::parse("2:,1:6mm,:9").unwrap()),
            planes: vec![
                ClipPlane::parse("1,1,0,0").unwrap(),
                ClipPlane::parse("0,-1,2,1.5").unwrap(),
                // Through voxel centres exactly: rounding decides.
                ClipPlane::parse("0.1,0,0.3,0.2").unwrap(),
            ],
        };
        let dims = [13, 7, 11];
        let vc = clip.voxels(dims, [1.0, 0.5, 2.0]).unwrap().unwrap();
        let mut kept = 0;
        for axis in 0..3 {
            let (ci, cj, ck) = ((axis + 1) % 3, (axis + 2) % 3, axis);
            for k in 0..dims[ck] {
                for j in 0..dims[cj] {
                    let (lo, hi) = vc.interval(axis, j, k);
                    for i in 0..dims[ci] {
                        let mut p = [0i64; 3];
                        (p[ci], p[cj], p[ck]) = (i as i64, j as i64, k as i64);
                        assert_eq!(vc.keeps(p), lo <= i && i < hi, "axis {axis} {p:?}");
                        kept += usize::from(vc.keeps(p));
                    }
                }
            }
        }
        assert!(kept > 30 && kept < 3 * 13 * 7 * 11 / 2, "{kept}");
    }

    #[test]
    fn bad_cuts_are_refused_with_the_reason() {
        for (s, want) in [
            ("1,2", "three ranges"),
            ("1:2,3,:", "LO:HI"),
            ("a:2,:,:", "not a number"),
            ("inf:,:,:", "finite"),
        ] {
            let e = Crop::parse(s).unwrap_err().to_string();
            assert!(e.contains(want), "{s}: {e}");
        }
        for (s, want) in [
            ("0,0,0,1", "zero"),
            ("1,0,1", "not four"),
            ("1,0,x,1", "four numbers"),
            ("nan,0,1,1", "finite"),
        ] {
            let e = ClipPlane::parse(s).unwrap_err().to_string();
            assert!(e.contains(want), "{s}: {e}");
        }
        let empty = Clip {
            crop: Some(Crop::parse("5:5,:,:").unwrap()),
            planes: vec![],
        };
        let e = empty.voxels([8; 3], [1.0; 3]).unwrap_err().to_string();
        assert!(e.contains("keeps no voxel along x"), "{e}");
        let many = Clip {
            crop: None,
            planes: vec![ClipPlane::parse("1,0,0,0").unwrap(); 7],
        };
        assert!(many
            .validate()
            .unwrap_err()
            .to_string()
            .contains("at most 6"));
    }
}
