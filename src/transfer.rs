//! Transfer functions: piecewise-linear opacity and RGB colour over the scalar value.
//!
//! Control points are `(value, opacity)` and `(value, [r, g, b])`, sorted by value; outside
//! the first and last point the end values hold. Presets are defined over the volume's value
//! range (greyscale ramp, MR) or in Hounsfield units (CT bone).
//!
//! 2D classification (VolPack's two classifier tables): an optional piecewise-linear ramp over
//! the gradient magnitude multiplies the scalar opacity, and voxels whose opacity is at or
//! under a minimum count as empty.

use crate::error::{Error, Result};

/// A piecewise-linear opacity and colour transfer function.
#[derive(Clone, Debug, PartialEq)]
pub struct TransferFunction {
    opacity: Vec<(f64, f64)>,
    color: Vec<(f64, [f64; 3])>,
    gradient_opacity: Option<Vec<(f64, f64)>>,
    min_opacity: f64,
}

/// The transfer function a volume gets when the scene names none: the preset the data
/// suggests and the value range it is laid over (what `shearwarp info` prints).
#[derive(Clone, Debug, PartialEq)]
pub struct DefaultTransfer {
    /// CT bone for CT (the file says so, or the values look like Hounsfield units with air),
    /// else MR.
    pub preset: Preset,
    /// The range the preset is laid over (for MR: from the top of the background to a
    /// robust maximum; for CT bone, whose points are in HU, the data's range).
    pub lo: f64,
    /// See `lo`.
    pub hi: f64,
    /// A grey window `[black, white]` over the data's robust range, for the intensity modes:
    /// from the top of the background (for CT, air) to the 99.5th percentile above it.
    pub window: [f64; 2],
    /// Why, in words.
    pub why: String,
}

/// Chooses the default transfer function from the data: the modality where the file says
/// it, else the histogram. The background is the histogram's first mode, up to the valley
/// after it; the range runs from that valley to the 99.5th percentile of the voxels above
/// it, so that a few bright outliers or a wide type range (an i16 MRI) do not push the
/// tissue into the dark end of the ramp.
pub fn default_for(vol: &crate::volume::Volume) -> DefaultTransfer {
    // Integer samples over a narrow range get a bin a value: finer bins would leave gaps
    // between the integers, which read as valleys.
    let st = vol.stats(1);
    let integer = vol.sample_type() != crate::volume::SampleType::F32;
    let bins = if integer {
        ((st.max - st.min) as usize + 1).clamp(1, 1024)
    } else {
        1024
    };
    let st = vol.stats(bins);
    let (min, max) = (st.min, st.max);
    let h = &st.histogram;
    let total: u64 = h.iter().sum();
    let width = if max > min {
        (max - min) / bins as f64
    } else {
        1.0
    };
    let value = |bin: usize| min + width * bin as f64;
    let modality = vol.modality().map(|m| m.to_ascii_uppercase());
    // Air in Hounsfield units: a crowd of voxels at about -1000 (whatever lies below it, such
    // as the -2048 or -3024 that scanners put outside their field of view).
    let air = if min <= -900.0 && max >= -1100.0 {
        let bin_of = |x: f64| (((x - min) / width).max(0.0) as usize).min(bins - 1);
        let n: u64 = h[bin_of(-1100.0)..=bin_of(-900.0)].iter().sum();
        n as f64 / total.max(1) as f64
    } else {
        0.0
    };
    let ct = match modality.as_deref() {
        Some("CT") => Some("the file says CT".to_string()),
        Some(_) => None,
        None if air > 0.05 => Some(format!(
            "no modality in the file; {:.0}% of the voxels at air's -1000 HU",
            100.0 * air
        )),
        None => None,
    };
    // The value below which a fraction `q` of the voxels from bin `from` on lie.
    let percentile = |from: usize, q: f64| {
        let rest: u64 = h[from..].iter().sum();
        let mut acc = 0u64;
        for (i, c) in h.iter().enumerate().skip(from) {
            acc += c;
            if acc as f64 >= q * rest as f64 {
                return value(i + 1).min(max);
            }
        }
        max
    };
    if let Some(why) = ct {
        let air = (-1000.0f64).clamp(min, max);
        let above_air = (((-900.0 - min) / width).max(0.0) as usize).min(bins - 1);
        let top = percentile(above_air, 0.995);
        return DefaultTransfer {
            preset: Preset::CtBone,
            lo: min,
            hi: max,
            window: [air, if top > air { top } else { max }],
            why,
        };
    }
    if total == 0 || max <= min {
        return DefaultTransfer {
            preset: Preset::Mr,
            lo: min,
            hi: max,
            window: [min, max],
            why: "a constant volume".into(),
        };
    }
    // Smoothed over five bins, so that the gaps of integer data do not make false modes.
    let s: Vec<f64> = (0..bins)
        .map(|i| {
            let (a, b) = (i.saturating_sub(2), (i + 3).min(bins));
            h[a..b].iter().sum::<u64>() as f64 / (b - a) as f64
        })
        .collect();
    // The first mode holding at least 1% of the voxels in its neighbourhood, then the valley
    // after it.
    let significant = total as f64 * 0.01 / 5.0;
    let mut m = 0;
    while m + 1 < bins && (s[m + 1] >= s[m] || s[m] < significant) {
        m += 1;
    }
    // Downhill from the mode to where the histogram has doubled again from the lowest point
    // passed (smaller bumps are noise in the background); the valley is that lowest point.
    let (mut v, mut lowest) = (m, s[m]);
    let mut i = m;
    while i + 1 < bins && s[i + 1] <= 2.0 * lowest + 0.1 * significant {
        i += 1;
        if s[i] < lowest {
            (v, lowest) = (i, s[i]);
        }
    }
    let below: u64 = h[..=v].iter().sum();
    // No background worth the name (next to nothing above it): the whole range.
    let (start, why_bg) = if v + 1 >= bins || ((total - below) as f64) < 0.001 * total as f64 {
        (0, "no separate background".to_string())
    } else {
        (
            v + 1,
            format!(
                "background up to {:.6} ({:.0}% of the voxels)",
                value(v + 1),
                100.0 * below as f64 / total as f64
            ),
        )
    };
    let (lo, hi) = (value(start), percentile(start, 0.995));
    let hi = if hi > lo { hi } else { max };
    DefaultTransfer {
        preset: Preset::Mr,
        lo,
        hi,
        window: [lo, hi],
        why: format!(
            "{}{why_bg}; range to the 99.5th percentile above it",
            match modality.as_deref() {
                Some(m) => format!("modality {m}; "),
                None => String::new(),
            }
        ),
    }
}

/// Named transfer-function presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Opacity and grey level both ramp linearly from the minimum to the maximum value.
    #[serde(alias = "gray")]
    Grey,
    /// CT bone in Hounsfield units: transparent below 150 HU, opaque ivory from 700 HU.
    #[serde(alias = "bone")]
    CtBone,
    /// MR head: faint soft tissue, brighter and more opaque toward the top of the range.
    #[serde(alias = "mri")]
    Mr,
}

impl Preset {
    /// The name `--preset` takes: `grey`, `ct-bone` or `mr`.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Grey => "grey",
            Preset::CtBone => "ct-bone",
            Preset::Mr => "mr",
        }
    }

    /// Parses `grey` (or `gray`), `ct-bone` or `mr`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "grey" | "gray" => Ok(Preset::Grey),
            "ct-bone" | "bone" => Ok(Preset::CtBone),
            "mr" | "mri" => Ok(Preset::Mr),
            _ => Err(Error::invalid(format!(
                "unknown transfer-function preset '{s}' (grey, ct-bone, mr)"
            ))),
        }
    }
}

impl TransferFunction {
    /// Builds a transfer function from control points (each list sorted here by value).
    /// Every value must be finite, opacities in [0, 1] and colours in [0, 1].
    pub fn new(mut opacity: Vec<(f64, f64)>, mut color: Vec<(f64, [f64; 3])>) -> Result<Self> {
        if opacity.is_empty() {
            return Err(Error::invalid("opacity transfer function has no points"));
        }
        if color.is_empty() {
            return Err(Error::invalid("colour transfer function has no points"));
        }
        for &(v, a) in &opacity {
            if !v.is_finite() || !a.is_finite() || !(0.0..=1.0).contains(&a) {
                return Err(Error::invalid(format!(
                    "opacity point {v}:{a} must have a finite value and an opacity in [0, 1]"
                )));
            }
        }
        for &(v, c) in &color {
            if !v.is_finite() || c.iter().any(|x| !x.is_finite() || !(0.0..=1.0).contains(x)) {
                return Err(Error::invalid(format!(
                    "colour point at {v} must have a finite value and components in [0, 1]"
                )));
            }
        }
        opacity.sort_by(|a, b| a.0.total_cmp(&b.0));
        color.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(TransferFunction {
            opacity,
            color,
            gradient_opacity: None,
            min_opacity: 0.0,
        })
    }

    /// Multiplies the opacity by a ramp over the gradient magnitude (2D classification).
    pub fn with_gradient_opacity(mut self, mut points: Vec<(f64, f64)>) -> Result<Self> {
        if points.is_empty() {
            return Err(Error::invalid("gradient opacity ramp has no points"));
        }
        for &(g, a) in &points {
            if !g.is_finite() || !a.is_finite() || !(0.0..=1.0).contains(&a) {
                return Err(Error::invalid(format!(
                    "gradient opacity point {g}:{a} must have a finite magnitude and an opacity in [0, 1]"
                )));
            }
        }
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        self.gradient_opacity = Some(points);
        Ok(self)
    }

    /// Voxels whose opacity is at or under `min` are empty (VolPack's `VP_MIN_VOXEL_OPACITY`).
    pub fn with_min_opacity(mut self, min: f64) -> Result<Self> {
        if !(0.0..1.0).contains(&min) {
            return Err(Error::invalid(format!(
                "minimum voxel opacity {min} must be in [0, 1)"
            )));
        }
        self.min_opacity = min;
        Ok(self)
    }

    /// The gradient-magnitude opacity ramp, if any.
    pub fn gradient_points(&self) -> Option<&[(f64, f64)]> {
        self.gradient_opacity.as_deref()
    }

    /// The minimum voxel opacity.
    pub fn min_opacity(&self) -> f64 {
        self.min_opacity
    }

    /// The gradient-magnitude factor at magnitude `g` (1 without a gradient ramp).
    pub fn gradient_factor(&self, g: f64) -> f64 {
        match &self.gradient_opacity {
            None => 1.0,
            Some(_) if g.is_nan() => 0.0,
            Some(p) => lerp_points(p, g, |a, b, t| a + (b - a) * t).clamp(0.0, 1.0),
        }
    }

    /// The largest gradient-magnitude factor over magnitudes `0 ..= g` (1 without a gradient
    /// ramp): the ramp at both ends and at every control point in between (both values of a
    /// step).
    pub fn max_gradient_factor(&self, g: f64) -> f64 {
        match &self.gradient_opacity {
            None => 1.0,
            Some(p) => p.iter().filter(|&&(x, _)| (0.0..=g).contains(&x)).fold(
                self.gradient_factor(0.0).max(self.gradient_factor(g)),
                |m, &(_, f)| m.max(f.clamp(0.0, 1.0)),
            ),
        }
    }

    /// A preset over the value range `[lo, hi]` of the volume.
    pub fn preset(p: Preset, lo: f64, hi: f64) -> Self {
        let span = if hi > lo { hi - lo } else { 1.0 };
        let at = |f: f64| lo + f * span;
        let (opacity, color) = match p {
            Preset::Grey => (
                vec![(lo, 0.0), (at(1.0), 1.0)],
                vec![(lo, [0.0; 3]), (at(1.0), [1.0; 3])],
            ),
            Preset::CtBone => (
                vec![(150.0, 0.0), (400.0, 0.15), (700.0, 0.9), (3071.0, 1.0)],
                vec![
                    (150.0, [0.55, 0.25, 0.15]),
                    (400.0, [0.9, 0.8, 0.65]),
                    (3071.0, [1.0, 1.0, 0.95]),
                ],
            ),
            Preset::Mr => (
                vec![
                    (lo, 0.0),
                    (at(0.12), 0.0),
                    (at(0.3), 0.04),
                    (at(0.6), 0.25),
                    (at(1.0), 0.6),
                ],
                vec![
                    (lo, [0.0; 3]),
                    (at(0.3), [0.75, 0.45, 0.35]),
                    (at(0.6), [0.95, 0.85, 0.7]),
                    (at(1.0), [1.0, 1.0, 1.0]),
                ],
            ),
        };
        TransferFunction {
            opacity,
            color,
            gradient_opacity: None,
            min_opacity: 0.0,
        }
    }

    /// Parses an opacity list `V:A,V:A,...`.
    pub fn parse_opacity(s: &str) -> Result<Vec<(f64, f64)>> {
        s.split(',')
            .map(|p| {
                let f: Vec<&str> = p.split(':').collect();
                if f.len() != 2 {
                    return Err(Error::invalid(format!(
                        "opacity point '{p}' is not VALUE:OPACITY"
                    )));
                }
                Ok((num(f[0], "opacity value")?, num(f[1], "opacity")?))
            })
            .collect()
    }

    /// Parses a colour list `V:R:G:B,...` (components in [0, 1]).
    pub fn parse_color(s: &str) -> Result<Vec<(f64, [f64; 3])>> {
        s.split(',')
            .map(|p| {
                let f: Vec<&str> = p.split(':').collect();
                if f.len() != 4 {
                    return Err(Error::invalid(format!(
                        "colour point '{p}' is not VALUE:R:G:B"
                    )));
                }
                Ok((
                    num(f[0], "colour value")?,
                    [num(f[1], "red")?, num(f[2], "green")?, num(f[3], "blue")?],
                ))
            })
            .collect()
    }

    /// The opacity control points.
    pub fn opacity_points(&self) -> &[(f64, f64)] {
        &self.opacity
    }
    /// The colour control points.
    pub fn color_points(&self) -> &[(f64, [f64; 3])] {
        &self.color
    }
    /// Replaces the opacity points.
    pub fn with_opacity(self, opacity: Vec<(f64, f64)>) -> Result<Self> {
        let t = TransferFunction::new(opacity, self.color)?;
        Ok(TransferFunction {
            gradient_opacity: self.gradient_opacity,
            min_opacity: self.min_opacity,
            ..t
        })
    }
    /// Replaces the colour points.
    pub fn with_color(self, color: Vec<(f64, [f64; 3])>) -> Result<Self> {
        let t = TransferFunction::new(self.opacity, color)?;
        Ok(TransferFunction {
            gradient_opacity: self.gradient_opacity,
            min_opacity: self.min_opacity,
            ..t
        })
    }

    /// Opacity at value `v` (NaN gives 0).
    pub fn opacity(&self, v: f64) -> f64 {
        if v.is_nan() {
            return 0.0;
        }
        lerp_points(&self.opacity, v, |a, b, t| a + (b - a) * t).clamp(0.0, 1.0)
    }

    /// Colour at value `v` (NaN gives black).
    pub fn color(&self, v: f64) -> [f64; 3] {
        if v.is_nan() {
            return [0.0; 3];
        }
        lerp_points(&self.color, v, |a, b, t| {
            [
                a[0] + (b[0] - a[0]) * t,
                a[1] + (b[1] - a[1]) * t,
                a[2] + (b[2] - a[2]) * t,
            ]
        })
    }
}

fn num(s: &str, what: &str) -> Result<f64> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| Error::invalid(format!("{what} '{s}' is not a number")))?;
    if !v.is_finite() {
        return Err(Error::invalid(format!("{what} '{s}' is not finite")));
    }
    Ok(v)
}

fn lerp_points<T: Copy>(pts: &[(f64, T)], v: f64, lerp: impl Fn(T, T, f64) -> T) -> T {
    let first = pts[0];
    if v <= first.0 {
        return first.1;
    }
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        if v <= b.0 {
            let span = b.0 - a.0;
            let t = if span > 0.0 { (v - a.0) / span } else { 1.0 };
            return lerp(a.1, b.1, t);
        }
    }
    pts[pts.len() - 1].1
}

/// Opacity corrected for a sample distance `ratio` times the unit distance:
/// `1 − (1 − α)^ratio`, computed as `−expm1(ratio · ln_1p(−α))` so that it stays accurate for
/// tiny opacities and exact at 0 and 1.
pub fn correct_opacity(alpha: f64, ratio: f64) -> f64 {
    OpacityCorrection::new(alpha).at(ratio)
}

/// [`correct_opacity`] of one opacity for many ratios: the logarithm taken once.
#[derive(Clone, Copy, Debug)]
pub struct OpacityCorrection {
    /// The opacity, NaN made 0 and clamped to [0, 1].
    alpha: f64,
    /// `ln_1p(−α)`.
    log: f64,
}

impl OpacityCorrection {
    /// The correction of opacity `alpha` (NaN counts as 0; clamped to [0, 1]).
    #[inline]
    pub fn new(alpha: f64) -> Self {
        let a = if alpha.is_nan() {
            0.0
        } else {
            alpha.clamp(0.0, 1.0)
        };
        OpacityCorrection {
            alpha: a,
            log: (-a).ln_1p(),
        }
    }

    /// The corrected opacity for sample distance `ratio`: [`correct_opacity`].
    #[inline]
    pub fn at(&self, ratio: f64) -> f64 {
        if self.alpha == 0.0 || self.alpha == 1.0 {
            return self.alpha;
        }
        (-(ratio * self.log).exp_m1()).clamp(0.0, 1.0)
    }
}
