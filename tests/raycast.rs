//! The reference ray caster against shear-warp, the metrics on hand-made images, and the
//! report's CSV.

mod common;
use common::{blue_gold as tf, one_light as lighting, volume_u8};
use shearwarp::metrics::{compare, ssim};
use shearwarp::report::{self, Method};
use shearwarp::Interp;
use shearwarp::{
    Axis, ClassifyOptions, DepthCue, Image, Mode, NanPolicy, Phantom, Precision, RayCastSettings,
    RenderSettings, Renderer, SampleType, View,
};

#[test]
fn axis_aligned_nearest_step_one_matches_shear_warp_to_1e5() {
    // Identity view, image = volume size: voxel (i, j) projects onto pixel (i, j), and both
    // renderers take voxel centres slice by slice.
    let n = 24;
    let vol = Phantom::MarschnerLobb.volume(n, SampleType::U8).unwrap();
    let r = Renderer::new(
        &vol,
        &tf(),
        ClassifyOptions {
            nan: NanPolicy::Error,
            shading: true,
            max_memory: None,
        },
    )
    .unwrap();
    let rc = RayCastSettings {
        interp: Interp::Nearest,
        step: 1.0,
        early_termination: false,
        precision: Precision::F64,
        preintegrated: false,
    };
    for mode in [Mode::Composite, Mode::Mip, Mode::Minip, Mode::Average] {
        for (lit, dc) in [
            (false, None),
            (
                true,
                Some(DepthCue {
                    front: 1.2,
                    density: 1.1,
                }),
            ),
        ] {
            let s = RenderSettings {
                mode,
                interp: Interp::Nearest,
                lighting: lit.then(lighting),
                depth_cue: dc,
                background: [0.0; 4],
                ..Default::default()
            };
            let view = View::builder().size(n, n).build().unwrap();
            let a = r.render(&view, &s).unwrap();
            let b = r.raycast(&view, &s, &rc).unwrap();
            let mut worst = 0.0f32;
            for (p, q) in a.data.iter().zip(&b.data) {
                for c in 0..4 {
                    worst = worst.max((p[c] - q[c]).abs());
                }
            }
            assert!(worst < 1e-5, "{mode:?} lit {lit}: worst difference {worst}");
            assert!(a.data.iter().any(|p| p[3] > 0.1));
        }
    }
}

#[test]
fn halving_the_step_moves_toward_the_reference() {
    let vol = Phantom::MarschnerLobb.volume(40, SampleType::U8).unwrap();
    let r = Renderer::new(&vol, &tf(), NanPolicy::Error).unwrap();
    let view = View::builder()
        .rotate(Axis::Y, 31.0)
        .rotate(Axis::X, -22.0)
        .size(48, 48)
        .build()
        .unwrap();
    let s = RenderSettings::default();
    let reference = r.raycast(&view, &s, &RayCastSettings::reference()).unwrap();
    let mut last = f64::INFINITY;
    for step in [2.0, 1.0, 0.5, 0.25] {
        let img = r
            .raycast(
                &view,
                &s,
                &RayCastSettings {
                    step,
                    precision: Precision::F32,
                    preintegrated: false,
                    ..RayCastSettings::reference()
                },
            )
            .unwrap();
        let e = compare(&img, &reference).unwrap().rmse;
        assert!(e < last, "step {step}: rmse {e} did not shrink from {last}");
        last = e;
    }
    assert!(last < 0.01);
}

#[test]
fn the_reference_is_deterministic_and_early_termination_costs_little() {
    let vol = Phantom::Sphere.volume(32, SampleType::U8).unwrap();
    let r = Renderer::new(&vol, &tf(), NanPolicy::Error).unwrap();
    let view = View::builder()
        .rotate(Axis::Y, 20.0)
        .size(40, 40)
        .build()
        .unwrap();
    let s = RenderSettings {
        max_opacity: 0.95,
        ..Default::default()
    };
    let a = r.raycast(&view, &s, &RayCastSettings::reference()).unwrap();
    let b = r.raycast(&view, &s, &RayCastSettings::reference()).unwrap();
    assert_eq!(a, b);
    let early = r
        .raycast(
            &view,
            &s,
            &RayCastSettings {
                early_termination: true,
                ..RayCastSettings::reference()
            },
        )
        .unwrap();
    // Stopping at 95 % opacity changes a pixel by at most the remaining 5 %.
    let e = compare(&early, &a).unwrap();
    assert!(e.max_abs <= 0.05 + 1e-6, "{e:?}");
}

fn image(w: usize, h: usize, f: impl Fn(usize, usize) -> [f32; 4]) -> Image {
    let mut data = Vec::new();
    for y in 0..h {
        for x in 0..w {
            data.push(f(x, y));
        }
    }
    Image {
        width: w,
        height: h,
        data,
    }
}

#[test]
fn metrics_on_hand_made_images() {
    let a = image(32, 24, |x, y| {
        let v = ((x * 7 + y * 3) % 17) as f32 / 16.0;
        [v, v * 0.5, 1.0 - v, 1.0]
    });
    let e = compare(&a, &a).unwrap();
    assert_eq!(e.rmse, 0.0);
    assert_eq!(e.max_abs, 0.0);
    assert!(e.psnr.is_infinite());
    assert!((e.ssim - 1.0).abs() < 1e-12);
    // A constant offset of 0.1 on one channel of four: RMSE = sqrt(0.01 / 4) = 0.05.
    let b = image(32, 24, |x, y| {
        let mut p = a.get(x, y);
        p[3] = 0.9;
        p
    });
    let e = compare(&b, &a).unwrap();
    let d = (1.0f32 - 0.9f32) as f64; // 0.1 as f32 makes it
    assert!((e.rmse - d / 2.0).abs() < 1e-12, "{e:?}");
    assert!((e.max_abs - d).abs() < 1e-12);
    assert!((e.psnr - 10.0 * (4.0 / (d * d)).log10()).abs() < 1e-9);
    // Alpha alone leaves the luminance, so SSIM stays 1.
    assert!((e.ssim - 1.0).abs() < 1e-12);
    // An inverted image is structurally anti-correlated.
    let inv = image(32, 24, |x, y| {
        let p = a.get(x, y);
        [1.0 - p[0], 1.0 - p[1], 1.0 - p[2], 1.0]
    });
    assert!(ssim(&inv, &a).unwrap() < 0.0);
    // Noise lowers SSIM but less than inversion.
    let noisy = image(32, 24, |x, y| {
        let p = a.get(x, y);
        let n = (((x * 31 + y * 17) % 7) as f32 - 3.0) * 0.02;
        [p[0] + n, p[1] + n, p[2] + n, 1.0]
    });
    let s = ssim(&noisy, &a).unwrap();
    assert!(s < 0.999 && s > 0.5, "{s}");
    assert!(compare(&a, &image(10, 10, |_, _| [0.0; 4])).is_err());
}

#[test]
fn report_csv_has_a_row_per_method_and_view_and_parses_back() {
    let vol = volume_u8([12, 10, 8], |x, y, z| {
        ((x * 20 + y * 5 + z * 9) % 256) as u8
    });
    let r = Renderer::new(&vol, &tf(), NanPolicy::Error).unwrap();
    let base = View::builder()
        .rotate(Axis::Y, 120.0)
        .rotate(Axis::X, -20.0)
        .size(16, 16)
        .build()
        .unwrap();
    let views = report::standard_views(&base).unwrap();
    assert_eq!(views.len(), 4);
    let methods = Method::standard();
    // Shear-warp nearest, bilinear, and bilinear supersampled five ways, each with early
    // termination off and on; the ray caster's 2 × 4 × 2.
    assert_eq!(methods.len(), 14 + 16);
    let mut calls = 0;
    let rows = report::run(
        &r,
        &views,
        &RenderSettings::default(),
        &methods,
        &RayCastSettings::reference(),
        1,
        &mut |_| calls += 1,
    )
    .unwrap();
    assert_eq!(calls, views.len() * (1 + methods.len()));
    assert_eq!(rows.len(), views.len() * methods.len());
    for (name, _) in &views {
        assert_eq!(
            rows.iter().filter(|r| &r.view == name).count(),
            methods.len()
        );
    }
    let csv = report::to_csv(&rows);
    assert_eq!(csv.lines().count(), rows.len() + 1);
    let back = report::parse_csv(&csv).unwrap();
    assert_eq!(back.len(), rows.len());
    for (a, b) in rows.iter().zip(&back) {
        assert_eq!(
            (&a.method, &a.interp, &a.view, a.step, a.early),
            (&b.method, &b.interp, &b.view, b.step, b.early)
        );
        assert!((a.err.rmse - b.err.rmse).abs() <= 1e-6 * a.err.rmse.max(1e-12));
    }
    let names: std::collections::BTreeSet<&str> = rows.iter().map(|r| r.method.as_str()).collect();
    assert_eq!(
        names.into_iter().collect::<Vec<_>>(),
        [
            "raycast",
            "shear-warp",
            "shear-warp-ss2",
            "shear-warp-ss2-z2",
            "shear-warp-ss2-z4",
            "shear-warp-ss4-z4",
            "shear-warp-ss4-z8"
        ]
    );
    assert!(report::parse_csv("nonsense").is_err());
    let svg = report::plot_svg(&rows[..methods.len()], "test");
    assert!(svg.starts_with("<svg") && svg.contains("polyline"));
    assert!(!report::pareto(&rows).is_empty());
    // Views: the fixed three, then the scene's own (it is rotated); named as what they are.
    let names: Vec<&str> = views.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["axis", "45deg", "oblique", "scene"]);
    // A view without rotations is the axis view, not an extra one under another name.
    let plain = View::builder().size(16, 16).build().unwrap();
    let names: Vec<String> = report::standard_views(&plain)
        .unwrap()
        .into_iter()
        .map(|(n, _)| n)
        .collect();
    assert_eq!(names, ["axis", "45deg", "oblique"]);
    // The table's columns line up whatever the longest method name.
    let table = report::table(&rows);
    let col = |line: &str| line.find(" bilinear").or_else(|| line.find(" nearest"));
    let starts: std::collections::BTreeSet<usize> = table.lines().skip(1).filter_map(col).collect();
    assert_eq!(starts.len(), 1, "{table}");
    // The plot: one legend entry per method (method, interpolation, step), each with its own
    // marker, all to the right of the axes (x >= 720), every point inside them.
    let series: std::collections::BTreeSet<String> = rows[..methods.len()]
        .iter()
        .map(|r| match r.step {
            Some(st) => format!("{} {} step {}", r.method, r.interp, st),
            None => format!("{} {}", r.method, r.interp),
        })
        .collect();
    let legend: Vec<&str> = svg
        .lines()
        .filter(|l| !l.starts_with("<g>") && l.contains("</text>") && !l.contains("<line"))
        .filter(|l| series.iter().any(|n| l.contains(&format!(">{n}</text>"))))
        .collect();
    assert_eq!(legend.len(), series.len(), "{svg}");
    let markers: std::collections::BTreeSet<String> = legend
        .iter()
        .map(|l| {
            let shape = l.split_whitespace().next().unwrap().to_string();
            let fill = l
                .split("fill=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap();
            format!("{shape} {fill}")
        })
        .collect();
    assert_eq!(markers.len(), series.len(), "markers repeat: {markers:?}");
    // A marker's x: a circle's cx, a square's x, a triangle's first point.
    let xs = |l: &str| -> f64 {
        let v = ["cx=\"", "x=\"", "points=\""]
            .iter()
            .find_map(|k| l.split(k).nth(1))
            .unwrap();
        v.split(['"', ',']).next().unwrap().parse().unwrap()
    };
    assert!(legend.iter().all(|l| xs(l) >= 700.0));
    assert!(svg
        .lines()
        .filter(|l| l.starts_with("<g>"))
        .all(|l| xs(l) < 700.0));
}

#[test]
fn methods_parse_from_their_names_and_bad_ones_say_why() {
    // Every standard method parses back from its name and parts.
    for m in Method::standard() {
        let mut text = m.name();
        let (Method::ShearWarp { interp, early, .. } | Method::RayCast { interp, early, .. }) = m;
        if interp == Interp::Nearest {
            text.push_str("-nearest");
        }
        if early {
            text.push_str("-early");
        }
        if let Method::RayCast { step, .. } = m {
            text.push_str(&format!("-step{step}"));
        }
        assert_eq!(Method::parse(&text).unwrap(), m, "{text}");
    }
    assert_eq!(
        Method::parse("rc-pre-step0.5").unwrap(),
        Method::RayCast {
            interp: Interp::Bilinear,
            step: 0.5,
            early: false,
            preintegrated: true
        }
    );
    assert_eq!(Method::parse("rc-pre").unwrap().name(), "raycast-pre");
    assert_eq!(Method::parse("sw-pre").unwrap().name(), "shear-warp-pre");
    for (bad, why) in [
        ("sw-ss9", "count from 1 to 8"),
        ("sw-z0", "count from 1 to 8"),
        ("sw-step2", "unknown part 'step2'"),
        ("rc-ss2", "unknown part 'ss2'"),
        ("rc-step0", "step in [1e-4, 1000]"),
        ("swx", "starts with sw"),
        ("", "starts with sw"),
    ] {
        let e = Method::parse(bad).unwrap_err().to_string();
        assert!(
            e.contains(why) && e.contains(&format!("'{bad}'")),
            "{bad}: {e}"
        );
    }
}
