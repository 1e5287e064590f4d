//! The error-against-run-time report: every method renders the same views, each image is
//! measured against the reference ray caster, and each method is timed (median over
//! repetitions). Rows go to a table, a CSV file and an SVG plot of error against time.

use std::fmt::Write as _;
use std::time::Instant;

use crate::error::{Error, Result};
use crate::factor::{Axis, View};
use crate::metrics::{compare, ImageError};
use crate::raycast::{Precision, RayCastSettings};
use crate::render::Renderer;
use crate::settings::{Interp, Progress, RenderSettings};

/// A rendering method and its settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Method {
    /// Shear-warp with this interpolation; `early` = early termination at the settings'
    /// threshold (0.95 when the settings have none).
    ShearWarp {
        /// Sampling within a slice.
        interp: Interp,
        /// Early ray termination.
        early: bool,
        /// Intermediate-image samples per voxel along each slice axis (1 = classic).
        supersample: usize,
        /// Samples per slice spacing along the ray (1 = classic).
        slice_samples: usize,
        /// Pre-integrated classification ([`RenderSettings::preintegrated`]).
        preintegrated: bool,
    },
    /// The ray caster (f32 accumulation).
    RayCast {
        /// Nearest or trilinear.
        interp: Interp,
        /// Step in units of the smallest spacing.
        step: f64,
        /// Early ray termination.
        early: bool,
        /// Pre-integrated classification ([`RayCastSettings::preintegrated`]).
        preintegrated: bool,
    },
}

impl Method {
    /// The methods of the standard report: shear-warp {nearest, bilinear} and bilinear
    /// supersampled (2× within slices; 2× within and 2×, 4× along the ray; 4× within and 4×,
    /// 8× along), each × {early off, on}; ray caster {nearest, trilinear} × step
    /// {2, 1, 0.5, 0.25} × {early off, on}. The error falls only when both densities rise
    /// (docs/accuracy.md, "The error floor"), so the supersampled methods raise them together.
    pub fn standard() -> Vec<Method> {
        let mut m = Vec::new();
        for (interp, supersample, slice_samples) in [
            (Interp::Nearest, 1, 1),
            (Interp::Bilinear, 1, 1),
            (Interp::Bilinear, 2, 1),
            (Interp::Bilinear, 2, 2),
            (Interp::Bilinear, 2, 4),
            (Interp::Bilinear, 4, 4),
            (Interp::Bilinear, 4, 8),
        ] {
            for early in [false, true] {
                m.push(Method::ShearWarp {
                    interp,
                    early,
                    supersample,
                    slice_samples,
                    preintegrated: false,
                });
            }
        }
        for interp in [Interp::Nearest, Interp::Bilinear] {
            for step in [2.0, 1.0, 0.5, 0.25] {
                for early in [false, true] {
                    m.push(Method::RayCast {
                        interp,
                        step,
                        early,
                        preintegrated: false,
                    });
                }
            }
        }
        m
    }
    /// [`Method::standard`] for `settings`: with shadows, the methods they take (shear-warp
    /// bilinear, the trilinear ray caster), none pre-integrated; with normals per sample
    /// (and lighting), the bilinear ones, shear-warp's pre-integrated (the path that has them).
    pub fn standard_for(settings: &RenderSettings) -> Vec<Method> {
        let all = Method::standard();
        let sample_normals = settings.sample_normals && settings.lighting.is_some();
        if settings.shadows.is_none() && !sample_normals {
            return all;
        }
        all.into_iter()
            .filter(|m| match *m {
                Method::ShearWarp { interp, .. } | Method::RayCast { interp, .. } => {
                    interp == Interp::Bilinear
                }
            })
            .map(|m| match m {
                Method::ShearWarp {
                    interp,
                    early,
                    supersample,
                    slice_samples,
                    ..
                } if sample_normals => Method::ShearWarp {
                    interp,
                    early,
                    supersample,
                    slice_samples,
                    preintegrated: true,
                },
                m => m,
            })
            .collect()
    }

    /// Parses a method as `compare --methods` takes it: `shear-warp` (or `sw`) or `raycast`
    /// (or `rc`), then any of `-nearest`, `-early`, `-pre` (pre-integrated classification),
    /// and for shear-warp `-ssN` (samples per voxel within slices, 1 to 8) and `-zM` (samples
    /// per slice spacing, 1 to 8), for the ray caster `-stepS` (voxels, default 1):
    /// `sw-ss4-z8`, `rc-step0.25-early`, `sw-pre`, `rc-pre-step0.5`.
    pub fn parse(text: &str) -> Result<Method> {
        let bad = |why: String| Error::invalid(format!("method '{text}': {why}"));
        let (shear_warp, rest) = [
            ("shear-warp", true),
            ("sw", true),
            ("raycast", false),
            ("rc", false),
        ]
        .iter()
        .find_map(|(name, sw)| {
            let rest = text.strip_prefix(name)?;
            (rest.is_empty() || rest.starts_with('-')).then_some((*sw, rest))
        })
        .ok_or_else(|| bad("starts with sw, shear-warp, rc or raycast".into()))?;
        let (mut interp, mut early, mut ss, mut z, mut step) = (Interp::Bilinear, false, 1, 1, 1.0);
        let mut preintegrated = false;
        for p in rest.split('-').skip(1) {
            let count = |n: &str| match n.parse::<usize>() {
                Ok(k) if (1..=8).contains(&k) => Ok(k),
                _ => Err(bad(format!("'{p}' needs a count from 1 to 8"))),
            };
            match p {
                "nearest" => interp = Interp::Nearest,
                "early" => early = true,
                "pre" => preintegrated = true,
                _ if shear_warp && p.starts_with("ss") => ss = count(&p[2..])?,
                _ if shear_warp && p.starts_with('z') => z = count(&p[1..])?,
                _ if !shear_warp && p.starts_with("step") => {
                    step = match p[4..].parse::<f64>() {
                        Ok(v) if v.is_finite() && (1e-4..=1e3).contains(&v) => v,
                        _ => return Err(bad(format!("'{p}' needs a step in [1e-4, 1000] voxels"))),
                    }
                }
                _ => {
                    let opts = if shear_warp {
                        "nearest, early, pre, ssN, zM"
                    } else {
                        "nearest, early, pre, stepS"
                    };
                    return Err(bad(format!("unknown part '{p}' (parts: {opts})")));
                }
            }
        }
        Ok(if shear_warp {
            Method::ShearWarp {
                interp,
                early,
                supersample: ss,
                slice_samples: z,
                preintegrated,
            }
        } else {
            Method::RayCast {
                interp,
                step,
                early,
                preintegrated,
            }
        })
    }
    /// `shear-warp` or `raycast`.
    pub fn family(&self) -> &'static str {
        match self {
            Method::ShearWarp { .. } => "shear-warp",
            Method::RayCast { .. } => "raycast",
        }
    }
    /// The method column: the family, with `-ss2`, `-ss4`, … for shear-warp supersampled
    /// within slices and `-z2`, … along the ray.
    pub fn name(&self) -> String {
        let mut n = String::from(self.family());
        if let Method::ShearWarp {
            supersample,
            slice_samples,
            ..
        } = self
        {
            if *supersample > 1 {
                let _ = write!(n, "-ss{supersample}");
            }
            if *slice_samples > 1 {
                let _ = write!(n, "-z{slice_samples}");
            }
        }
        if let Method::RayCast {
            preintegrated: true,
            ..
        }
        | Method::ShearWarp {
            preintegrated: true,
            ..
        } = self
        {
            n.push_str("-pre");
        }
        n
    }
    fn interp_name(&self) -> &'static str {
        match self {
            Method::ShearWarp { interp, .. } | Method::RayCast { interp, .. } => match interp {
                Interp::Nearest => "nearest",
                Interp::Bilinear if matches!(self, Method::ShearWarp { .. }) => "bilinear",
                Interp::Bilinear => "trilinear",
            },
        }
    }
}

/// One measured (method, view) pair.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// `shear-warp` or `raycast`.
    pub method: String,
    /// `nearest`, `bilinear` or `trilinear`.
    pub interp: String,
    /// Ray step (None for shear-warp).
    pub step: Option<f64>,
    /// Early termination threshold (None = off).
    pub early: Option<f32>,
    /// View name.
    pub view: String,
    /// Median milliseconds per frame.
    pub ms: f64,
    /// Error against the reference.
    pub err: ImageError,
}

/// The report's standard views, at the given view's size and zoom: `axis` (axis-aligned),
/// `45deg` (exactly 45° between two axes), `oblique` (x:28, then y:−61), and `scene`, the
/// given view itself, when it is none of those (a view without rotations is `axis`).
///
/// A perspective `base` makes every view perspective with its field of view.
pub fn standard_views(base: &View) -> Result<Vec<(String, View)>> {
    let mut b = View::builder()
        .size(base.width(), base.height())
        .zoom(base.zoom());
    if let Some(fov) = base.perspective() {
        b = b.perspective(fov);
    }
    let mut views = vec![
        ("axis".to_string(), b.clone().build()?),
        (
            "45deg".to_string(),
            b.clone().rotate(Axis::Y, 45.0).build()?,
        ),
        (
            "oblique".to_string(),
            b.rotate(Axis::X, 28.0).rotate(Axis::Y, -61.0).build()?,
        ),
    ];
    let same = |v: &View| v.rotation().abs_diff_eq(base.rotation(), 1e-12);
    if !views.iter().any(|(_, v)| same(v)) {
        views.push(("scene".to_string(), base.clone()));
    }
    Ok(views)
}

/// Runs every method on every view (on a perspective view, the shear-warp methods it has:
/// one sample per slice, not pre-integrated): the reference ray caster (`reference`: usually
/// [`RayCastSettings::reference`]) once per view, each method `reps` times (the median is
/// reported). Progress counts renders.
pub fn run(
    r: &Renderer,
    views: &[(String, View)],
    settings: &RenderSettings,
    methods: &[Method],
    reference: &RayCastSettings,
    reps: usize,
    progress: &mut dyn FnMut(Progress),
) -> Result<Vec<Row>> {
    if reps == 0 {
        return Err(Error::invalid("repetitions must be at least 1"));
    }
    let threshold = if settings.max_opacity < 1.0 {
        settings.max_opacity
    } else {
        0.95
    };
    let total = (views.len() * (1 + methods.len() * reps)) as u64;
    let mut done = 0u64;
    let mut tick = |progress: &mut dyn FnMut(Progress)| {
        done += 1;
        progress(Progress {
            stage: "compare",
            done,
            total,
        });
    };
    let mut rows = Vec::new();
    for (name, view) in views {
        let reference = r.raycast(view, settings, reference)?;
        tick(progress);
        for m in methods {
            // Perspective shear-warp has one sample per slice, classic classification.
            if let (
                Some(_),
                Method::ShearWarp {
                    slice_samples,
                    preintegrated,
                    ..
                },
            ) = (view.perspective(), m)
            {
                if *slice_samples > 1 || *preintegrated {
                    for _ in 0..reps {
                        tick(progress);
                    }
                    continue;
                }
            }
            let early = match m {
                Method::ShearWarp { early, .. } | Method::RayCast { early, .. } => *early,
            };
            let s = RenderSettings {
                max_opacity: if early { threshold } else { 1.0 },
                ..settings.clone()
            };
            let mut times = Vec::with_capacity(reps);
            let mut img = None;
            for _ in 0..reps {
                let t = Instant::now();
                let out = match m {
                    Method::ShearWarp {
                        interp,
                        supersample,
                        slice_samples,
                        preintegrated,
                        ..
                    } => r.render(
                        view,
                        &RenderSettings {
                            interp: *interp,
                            supersample: *supersample,
                            slice_samples: *slice_samples,
                            preintegrated: *preintegrated,
                            ..s.clone()
                        },
                    )?,
                    Method::RayCast {
                        interp,
                        step,
                        preintegrated,
                        ..
                    } => r.raycast(
                        view,
                        &s,
                        &RayCastSettings {
                            interp: *interp,
                            step: *step,
                            early_termination: early,
                            precision: Precision::F32,
                            preintegrated: *preintegrated,
                        },
                    )?,
                };
                times.push(t.elapsed().as_secs_f64() * 1e3);
                img = Some(out);
                tick(progress);
            }
            times.sort_by(f64::total_cmp);
            let err = compare(img.as_ref().expect("reps >= 1"), &reference)?;
            rows.push(Row {
                method: m.name(),
                interp: m.interp_name().into(),
                step: match m {
                    Method::RayCast { step, .. } => Some(*step),
                    _ => None,
                },
                early: early.then_some(threshold),
                view: name.clone(),
                ms: times[times.len() / 2],
                err,
            });
        }
    }
    Ok(rows)
}

/// The CSV header.
pub const CSV_HEADER: &str = "method,interp,step,early,view,ms,rmse,psnr,maxerr,ssim";

/// Rows as CSV (`step` and `early` empty when not applicable, `psnr` `inf` for identical
/// images).
pub fn to_csv(rows: &[Row]) -> String {
    let mut s = String::from(CSV_HEADER);
    s.push('\n');
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{:.4},{:.6e},{:.4},{:.6e},{:.6}",
            r.method,
            r.interp,
            r.step.map(|x| x.to_string()).unwrap_or_default(),
            r.early.map(|x| x.to_string()).unwrap_or_default(),
            r.view,
            r.ms,
            r.err.rmse,
            r.err.psnr,
            r.err.max_abs,
            r.err.ssim
        );
    }
    s
}

/// Parses CSV written by [`to_csv`].
pub fn parse_csv(text: &str) -> Result<Vec<Row>> {
    let mut lines = text.lines();
    if lines.next() != Some(CSV_HEADER) {
        return Err(Error::format("csv", "missing or wrong header"));
    }
    let bad = |l: &str| Error::format("csv", format!("bad row '{l}'"));
    lines
        .filter(|l| !l.is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != 10 {
                return Err(bad(l));
            }
            let num = |s: &str| s.parse::<f64>().map_err(|_| bad(l));
            let opt = |s: &str| -> Result<Option<f64>> {
                if s.is_empty() {
                    Ok(None)
                } else {
                    num(s).map(Some)
                }
            };
            Ok(Row {
                method: f[0].into(),
                interp: f[1].into(),
                step: opt(f[2])?,
                early: opt(f[3])?.map(|x| x as f32),
                view: f[4].into(),
                ms: num(f[5])?,
                err: ImageError {
                    rmse: num(f[6])?,
                    psnr: num(f[7])?,
                    max_abs: num(f[8])?,
                    ssim: num(f[9])?,
                },
            })
        })
        .collect()
}

/// A fixed-width text table of the rows.
pub fn table(rows: &[Row]) -> String {
    // Columns as wide as their longest entry.
    let wv = rows.iter().map(|r| r.view.len()).max().unwrap_or(0).max(4);
    let wm = rows
        .iter()
        .map(|r| r.method.len())
        .max()
        .unwrap_or(0)
        .max(6);
    let mut s = format!(
        "{:<wv$} {:<wm$} {:<9} {:>5} {:>6} {:>10} {:>10} {:>8} {:>8} {:>7}\n",
        "view", "method", "interp", "step", "early", "ms", "rmse", "psnr", "maxerr", "ssim"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<wv$} {:<wm$} {:<9} {:>5} {:>6} {:>10.3} {:>10.5} {:>8.2} {:>8.4} {:>7.4}",
            r.view,
            r.method,
            r.interp,
            r.step.map(|x| x.to_string()).unwrap_or_else(|| "-".into()),
            r.early
                .map(|x| x.to_string())
                .unwrap_or_else(|| "off".into()),
            r.ms,
            r.err.rmse,
            r.err.psnr,
            r.err.max_abs,
            r.err.ssim
        );
    }
    s
}

/// The rows on the Pareto front of (time, RMSE): none other is both faster and more accurate.
pub fn pareto(rows: &[Row]) -> Vec<&Row> {
    let mut front: Vec<&Row> = rows
        .iter()
        .filter(|a| {
            !rows.iter().any(|b| {
                (b.ms < a.ms && b.err.rmse <= a.err.rmse)
                    || (b.ms <= a.ms && b.err.rmse < a.err.rmse)
            })
        })
        .collect();
    front.sort_by(|a, b| a.ms.total_cmp(&b.ms));
    front
}

/// An SVG plot of RMSE against milliseconds (both log scales) for the rows of one view, one
/// colour per method family and interpolation, the Pareto front joined.
pub fn plot_svg(rows: &[Row], title: &str) -> String {
    // The plot is w wide; the legend sits to its right, outside the axes, so that it never
    // covers a point.
    let (w, h, m, legend_w) = (720.0, 480.0, 70.0, 260.0);
    let pos: Vec<&Row> = rows
        .iter()
        .filter(|r| r.ms > 0.0 && r.err.rmse > 0.0)
        .collect();
    let lg = |x: f64| x.log10();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for r in &pos {
        x0 = x0.min(lg(r.ms));
        x1 = x1.max(lg(r.ms));
        y0 = y0.min(lg(r.err.rmse));
        y1 = y1.max(lg(r.err.rmse));
    }
    if pos.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, -3.0, 0.0);
    }
    let (x0, x1) = (x0.floor(), x1.ceil().max(x0.floor() + 1.0));
    let (y0, y1) = (y0.floor(), y1.ceil().max(y0.floor() + 1.0));
    let px = |ms: f64| m + (lg(ms) - x0) / (x1 - x0) * (w - 2.0 * m);
    let py = |e: f64| h - m - (lg(e) - y0) / (y1 - y0) * (h - 2.0 * m);
    // One marker (shape and colour) per method: the series, in the order they come.
    let series = |r: &Row| match r.step {
        Some(st) => format!("{} {} step {}", r.method, r.interp, st),
        None => format!("{} {}", r.method, r.interp),
    };
    // The shape tells the method family and interpolation (circle: shear-warp; triangle,
    // square: the ray caster nearest, trilinear), the colour the configuration within it.
    let shape_of = |r: &Row| match (r.method.starts_with("shear-warp"), r.interp.as_str()) {
        (true, _) => 0,
        (false, "nearest") => 2,
        _ => 1,
    };
    let mut names: Vec<String> = Vec::new();
    let mut styles: Vec<(usize, usize)> = Vec::new();
    for r in &pos {
        let n = series(r);
        if !names.contains(&n) {
            let shape = shape_of(r);
            let colour = styles.iter().filter(|(s, _)| *s == shape).count();
            names.push(n);
            styles.push((shape, colour));
        }
    }
    const COLOURS: [&str; 7] = [
        "#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf",
    ];
    let marker = |k: usize, x: f64, y: f64, stroke: &str| -> String {
        let (shape, colour) = styles[k];
        let c = COLOURS[colour % COLOURS.len()];
        let style = format!(r#"fill="{c}" stroke="black" stroke-width="{stroke}""#);
        match shape {
            0 => format!(r#"<circle cx="{x:.1}" cy="{y:.1}" r="5" {style}/>"#),
            1 => format!(
                r#"<rect x="{:.1}" y="{:.1}" width="9" height="9" {style}/>"#,
                x - 4.5,
                y - 4.5
            ),
            _ => format!(
                r#"<polygon points="{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}" {style}/>"#,
                x,
                y - 6.0,
                x - 5.5,
                y + 4.5,
                x + 5.5,
                y + 4.5
            ),
        }
    };
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}" height="{h}" font-family="sans-serif" font-size="12">
<rect width="100%" height="100%" fill="white"/>
<text x="{}" y="20" text-anchor="middle" font-size="14">{title}</text>
<line x1="{m}" y1="{}" x2="{}" y2="{}" stroke="black"/><line x1="{m}" y1="{m}" x2="{m}" y2="{}" stroke="black"/>
<text x="{}" y="{}" text-anchor="middle">median ms per frame (log)</text>
<text x="18" y="{}" transform="rotate(-90 18 {})" text-anchor="middle">RMSE vs reference (log)</text>
"#,
        w + legend_w,
        w / 2.0,
        h - m,
        w - m,
        h - m,
        h - m,
        w / 2.0,
        h - 25.0,
        h / 2.0,
        h / 2.0
    );
    for d in x0 as i32..=x1 as i32 {
        let x = px(10f64.powi(d));
        let _ = writeln!(
            s,
            r#"<line x1="{x}" y1="{}" x2="{x}" y2="{}" stroke="black"/><text x="{x}" y="{}" text-anchor="middle">{}</text>"#,
            h - m,
            h - m + 5.0,
            h - m + 18.0,
            10f64.powi(d)
        );
    }
    for d in y0 as i32..=y1 as i32 {
        let y = py(10f64.powi(d));
        let _ = writeln!(
            s,
            r#"<line x1="{}" y1="{y}" x2="{m}" y2="{y}" stroke="black"/><text x="{}" y="{}" text-anchor="end">1e{d}</text>"#,
            m - 5.0,
            m - 8.0,
            y + 4.0
        );
    }
    let front = pareto(&pos.iter().map(|r| (*r).clone()).collect::<Vec<_>>())
        .iter()
        .map(|r| format!("{:.1},{:.1}", px(r.ms), py(r.err.rmse)))
        .collect::<Vec<_>>()
        .join(" ");
    let _ = writeln!(
        s,
        r#"<polyline points="{front}" fill="none" stroke="grey" stroke-dasharray="4 3"/>"#
    );
    for r in &pos {
        let label = series(r);
        let k = names.iter().position(|n| *n == label).expect("listed");
        let stroke = if r.early.is_some() { "2" } else { "0.5" };
        let _ = writeln!(
            s,
            r#"<g><title>{label}, early {}</title>{}</g>"#,
            r.early
                .map(|x| x.to_string())
                .unwrap_or_else(|| "off".into()),
            marker(k, px(r.ms), py(r.err.rmse), stroke)
        );
    }
    for (k, name) in names.iter().enumerate() {
        let y = m + 18.0 * k as f64;
        let _ = writeln!(
            s,
            r#"{}<text x="{}" y="{}">{name}</text>"#,
            marker(k, w, y, "0.5"),
            w + 12.0,
            y + 4.0
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="40" text-anchor="middle">thick outline: early termination; dashed: Pareto front</text></svg>"#,
        w / 2.0
    );
    s
}
