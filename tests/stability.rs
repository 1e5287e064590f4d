//! Numerical stability on stiff and extreme cases: opacity correction, thin media,
//! views at and near the 45° axis switch, degenerate and anisotropic volumes, extreme zooms
//! and sizes, non-finite float data.

mod common;
use common::volume_u8;
use shearwarp::metrics::compare;
use shearwarp::transfer::correct_opacity;
use shearwarp::{
    Axis, Error, Image, NanPolicy, Phantom, RayCastSettings, RenderSettings, Renderer, SampleType,
    Samples, TransferFunction, View, Volume,
};

fn grey(points: Vec<(f64, f64)>) -> TransferFunction {
    TransferFunction::new(points, vec![(0.0, [0.0; 3]), (255.0, [1.0; 3])]).unwrap()
}

/// Every pixel of a final image finite. (The warp and the ray caster clamp every channel to
/// [0, 1], so a range check there would be certain; NaN would pass the clamp.)
fn finite(img: &Image) -> bool {
    img.data.iter().all(|p| p.iter().all(|c| c.is_finite()))
}

/// Renders `v` after checking its intermediate image, before the warp's clamp: every pixel
/// finite, its opacity in [0, 1] and its colour not negative nor above what its opacity allows;
/// then checks that the final image is finite.
fn render_checked(r: &Renderer, v: &View, s: &RenderSettings) -> Image {
    let f = r.factorize(v).unwrap();
    let inter = r.intermediate(&f, s).unwrap();
    let composite = s.mode == shearwarp::Mode::Composite;
    // The largest colour a pixel of opacity a may have: a (premultiplied) unshaded, times the
    // fog's front factor when above 1; 1 in the intensity modes; none under shading.
    let fog = s.depth_cue.map_or(1.0, |d| d.front.max(1.0) as f32);
    let most = |a: f32| match (composite, s.lighting.is_some()) {
        (true, false) => a * fog,
        (true, true) => f32::INFINITY,
        (false, _) => 1.0,
    };
    for y in 0..inter.height {
        for x in 0..inter.width {
            let p = inter.get(x, y);
            let ok = p.iter().all(|c| c.is_finite() && *c >= -1e-6)
                && p[3] <= 1.0 + 1e-6
                && p[..3].iter().all(|&c| c <= most(p[3]) + 1e-5);
            assert!(ok, "intermediate pixel ({x}, {y}) {p:?}");
        }
    }
    let img = r.render(v, s).unwrap();
    assert!(finite(&img));
    img
}

#[test]
fn opacity_correction_is_stable_over_stiff_ranges() {
    for ia in 0..=70 {
        let alpha = if ia == 70 {
            1.0
        } else {
            10f64.powf(-7.0 + ia as f64 / 10.0)
        };
        for ik in 0..=60 {
            let k = 10f64.powf(-3.0 + ik as f64 / 10.0);
            let a = correct_opacity(alpha, k);
            assert!(
                a.is_finite() && (0.0..=1.0).contains(&a),
                "α {alpha} k {k}: {a}"
            );
            if alpha < 1.0 {
                // Against the definition in f64 where it is well conditioned.
                let naive = 1.0 - (1.0 - alpha).powf(k);
                if naive > 1e-6 && naive < 1.0 - 1e-6 {
                    assert!(
                        (a - naive).abs() <= 1e-9 * naive,
                        "α {alpha} k {k}: {a} vs {naive}"
                    );
                }
                // Tiny opacities keep their relative precision: α' = kα(1 + (1 − k)α/2 + …).
                if alpha * k < 1e-8 {
                    let series = alpha * k * (1.0 + (1.0 - k) * alpha / 2.0);
                    assert!(
                        (a / series - 1.0).abs() < 1e-9 + alpha * alpha,
                        "α {alpha} k {k}"
                    );
                }
            } else {
                assert_eq!(a, 1.0);
            }
        }
        assert_eq!(correct_opacity(0.0, 3.0), 0.0);
    }
    for bad in [f64::NAN, -1.0, 2.0, f64::INFINITY] {
        let a = correct_opacity(bad, 1.5);
        assert!(a.is_finite() && (0.0..=1.0).contains(&a));
    }
}

/// Front-to-back (the compositor's form) and back-to-front accumulation of one ray in f32.
fn front_to_back(alphas: &[f32]) -> f32 {
    alphas.iter().fold(0.0f32, |a, &s| a + (1.0 - a) * s)
}
fn back_to_front(alphas: &[f32]) -> f32 {
    alphas.iter().rev().fold(0.0f32, |a, &s| s + (1.0 - s) * a)
}
fn exact(alphas: &[f32]) -> f64 {
    1.0 - alphas.iter().map(|&a| 1.0 - a as f64).product::<f64>()
}

#[test]
fn thin_media_accumulate_to_1e5_in_f32() {
    let n = 4096;
    let alpha = 1e-4f64;
    let want = 1.0 - (1.0 - alpha).powi(n as i32);
    // The renderer: a 2×2×4096 column of α = 1e-4 voxels seen along z; intermediate pixel
    // (1, 1) takes voxel column (1, 1) alone.
    let vol = volume_u8([2, 2, n], |_, _, _| 100);
    let tf =
        TransferFunction::new(vec![(0.0, alpha), (255.0, alpha)], vec![(0.0, [1.0; 3])]).unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let f = r.factorize(&View::builder().build().unwrap()).unwrap();
    assert_eq!(f.axis, 2);
    let inter = r.intermediate(&f, &RenderSettings::default()).unwrap();
    let got = inter.get(1, 1)[3] as f64;
    assert!((got - want).abs() < 1e-5, "renderer {got}, want {want}");
    // The two accumulation orders against f64, on the thin case and a mixed thin/opaque ray.
    let thin = vec![alpha as f32; n];
    let mut mixed = thin.clone();
    for i in (0..n).step_by(512) {
        mixed[i] = 0.6;
    }
    // Front to back (what the compositor uses) stays within 1e-5 on both; back to front
    // loses more on the thin ray, where each step scales the whole sum by (1 − α) rounded to
    // f32 (see src/composite.rs).
    for (ray, name) in [(&thin, "thin"), (&mixed, "mixed")] {
        let e = exact(ray);
        let (ftb, btf) = (
            (front_to_back(ray) as f64 - e).abs(),
            (back_to_front(ray) as f64 - e).abs(),
        );
        eprintln!("{name}: front-to-back error {ftb:.2e}, back-to-front error {btf:.2e}");
        assert!(ftb < 1e-5, "{name}: front to back {ftb}");
        if name == "thin" {
            assert!(btf > ftb, "back to front {btf} vs front to back {ftb}");
        }
    }
}

#[test]
fn steep_transfer_functions_render_without_nan_or_overshoot() {
    let vol = Phantom::MarschnerLobb.volume(32, SampleType::U8).unwrap();
    let step = grey(vec![
        (0.0, 0.0),
        (127.0, 0.0),
        (127.000001, 1.0),
        (255.0, 1.0),
    ]);
    let r = Renderer::new(&vol, &step, NanPolicy::Error).unwrap();
    for deg in [0.0, 17.0, 45.0, 133.0] {
        let v = View::builder()
            .rotate(Axis::Y, deg)
            .rotate(Axis::X, 21.0)
            .size(48, 48)
            .build()
            .unwrap();
        render_checked(&r, &v, &RenderSettings::default());
        let rc = r
            .raycast(
                &v,
                &RenderSettings::default(),
                &RayCastSettings::reference(),
            )
            .unwrap();
        assert!(finite(&rc));
    }
}

fn brain() -> (Renderer, RenderSettings) {
    let sc = shearwarp::Scene::demo();
    let vol = sc.load_volume().unwrap();
    let tf = sc.transfer_function(vol.sample_type(), 0.0, 255.0).unwrap();
    (
        Renderer::new(&vol, &tf, sc.classify_options().unwrap()).unwrap(),
        sc.settings().unwrap(),
    )
}

#[test]
fn views_at_and_near_45_degrees_are_finite_and_continuous() {
    let (r, s) = brain();
    let view = |deg: f64| {
        View::builder()
            .rotate(Axis::Y, deg)
            .size(96, 96)
            .build()
            .unwrap()
    };
    let one_degree = compare(
        &r.render(&view(44.5), &s).unwrap(),
        &r.render(&view(45.5), &s).unwrap(),
    )
    .unwrap()
    .rmse;
    for eps in [1e-12f64, 1e-9, 1e-6, 1e-3] {
        let d = eps.to_degrees();
        let (a, b) = (
            render_checked(&r, &view(45.0 - d), &s),
            render_checked(&r, &view(45.0 + d), &s),
        );
        let (fa, fb) = (
            r.factorize(&view(45.0 - d)).unwrap(),
            r.factorize(&view(45.0 + d)).unwrap(),
        );
        let across = compare(&a, &b).unwrap().rmse;
        eprintln!(
            "ε {eps:e} rad: RMSE across the switch {across:.2e}, views 1° apart {one_degree:.2e}"
        );
        assert!(
            across <= one_degree,
            "ε {eps}: axes {} / {}, RMSE across the switch {across} > 1° apart {one_degree}",
            fa.axis,
            fb.axis
        );
    }
    // Both sides of the switch stay within the stated error of the reference.
    let d = 1e-3f64.to_degrees();
    for v in [view(45.0 - d), view(45.0 + d)] {
        let e = compare(
            &r.render(&v, &s).unwrap(),
            &r.raycast(&v, &s, &RayCastSettings::reference()).unwrap(),
        )
        .unwrap();
        assert!(e.rmse < 0.05, "{e:?}");
    }
    // Near the (1, 1, 1) diagonal, where three axes tie.
    let diag_at = |e: f64| {
        View::builder()
            .rotate(Axis::Y, 45.0 + e.to_degrees())
            .rotate(Axis::X, 35.264389682754654 - e.to_degrees())
            .size(96, 96)
            .build()
            .unwrap()
    };
    for eps in [0.0, 1e-12, 1e-9, 1e-6, 1e-3, -1e-3] {
        let img = render_checked(&r, &diag_at(eps), &s);
        let across = compare(&img, &r.render(&diag_at(-eps), &s).unwrap())
            .unwrap()
            .rmse;
        assert!(across <= one_degree, "diagonal ε {eps}: {across}");
    }
    // The switch really happens between 45° − 1e-3 rad and 45° + 1e-3 rad.
    let d = 1e-3f64.to_degrees();
    assert_ne!(
        r.factorize(&view(45.0 - d)).unwrap().axis,
        r.factorize(&view(45.0 + d)).unwrap().axis
    );
    // Exactly 45°, and the (1, 1, 1) diagonal, against the reference.
    let diag = View::builder()
        .rotate(Axis::Y, 45.0)
        .rotate(Axis::X, 35.264389682754654)
        .size(96, 96)
        .build()
        .unwrap();
    for v in [view(45.0), diag] {
        let img = r.render(&v, &s).unwrap();
        let reference = r.raycast(&v, &s, &RayCastSettings::reference()).unwrap();
        let e = compare(&img, &reference).unwrap();
        eprintln!("against the reference: {e:?}");
        assert!(e.rmse < 0.05, "{e:?}");
    }
}

#[test]
fn negative_directions_and_half_turns_stay_finite() {
    let (r, s) = brain();
    for (ax, deg) in [
        (Axis::Y, 180.0),
        (Axis::X, 180.0),
        (Axis::Z, 180.0),
        (Axis::Y, -90.0),
        (Axis::X, -135.0),
        (Axis::Y, 225.0),
    ] {
        let v = View::builder()
            .rotate(ax, deg)
            .size(64, 64)
            .build()
            .unwrap();
        let img = render_checked(&r, &v, &s);
        assert!(
            img.data.iter().any(|p| p[0] > 0.05),
            "{ax:?} {deg}: empty image"
        );
    }
}

#[test]
fn degenerate_and_anisotropic_volumes_render() {
    let tf = grey(vec![(0.0, 0.0), (100.0, 1.0)]);
    for dims in [
        [1, 1, 1],
        [1, 9, 1],
        [9, 1, 1],
        [2048, 2, 2],
        [2, 2, 2048],
        [3, 1, 7],
    ] {
        let vol = volume_u8(dims, |x, y, z| (150 + (x + y + z) % 100) as u8);
        let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
        for (ax, deg) in [
            (Axis::Y, 0.0),
            (Axis::Y, 45.0),
            (Axis::X, 70.0),
            (Axis::Z, 30.0),
        ] {
            let v = View::builder()
                .rotate(ax, deg)
                .size(32, 32)
                .build()
                .unwrap();
            render_checked(&r, &v, &RenderSettings::default());
            let rc = r
                .raycast(
                    &v,
                    &RenderSettings::default(),
                    &RayCastSettings::reference(),
                )
                .unwrap();
            assert!(finite(&rc), "{dims:?}");
        }
    }
    // Spacing 1:1000: the slice axis is the one most parallel to the view in voxel space.
    let mut vol = volume_u8([16, 16, 16], |_, _, _| 200);
    vol.set_spacing([1.0, 1.0, 1000.0]).unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let v = View::builder()
        .rotate(Axis::Y, 5.0)
        .size(32, 32)
        .build()
        .unwrap();
    let f = r.factorize(&v).unwrap();
    let d = f.direction.abs();
    assert_eq!(f.axis, if d.x >= d.z { 0 } else { 2 });
    render_checked(&r, &v, &RenderSettings::default());
}

#[test]
fn all_transparent_is_exactly_background_and_all_opaque_shows_the_front_face() {
    let bg = [0.2, 0.3, 0.4, 1.0];
    let s = RenderSettings {
        background: bg,
        ..Default::default()
    };
    let vol = volume_u8([12, 12, 12], |x, y, z| (x + y + z) as u8);
    let none = Renderer::new(
        &vol,
        &grey(vec![(0.0, 0.0), (255.0, 0.0)]),
        NanPolicy::Error,
    )
    .unwrap();
    let view = View::builder()
        .rotate(Axis::Y, 33.0)
        .size(40, 40)
        .build()
        .unwrap();
    assert!(none
        .render(&view, &s)
        .unwrap()
        .data
        .iter()
        .all(|p| *p == bg));
    // Opaque everywhere, grey level by z: seen along z (front is z = 0), every pixel well inside
    // the footprint shows its front voxel's colour.
    let n = 16;
    let vol = volume_u8([n; 3], |_, _, z| (100 + 5 * z) as u8);
    let r = Renderer::new(
        &vol,
        &grey(vec![(0.0, 1.0), (255.0, 1.0)]),
        NanPolicy::Error,
    )
    .unwrap();
    let img = r
        .render(&View::builder().size(n, n).build().unwrap(), &s)
        .unwrap();
    for y in 1..n {
        for x in 1..n {
            let p = img.get(x, y);
            assert!(
                (p[0] - 100.0 / 255.0).abs() < 1e-6 && p[3] == 1.0,
                "({x},{y}) {p:?}"
            );
        }
    }
}

#[test]
fn extreme_zooms_and_sizes() {
    let vol = Phantom::Sphere.volume(16, SampleType::U8).unwrap();
    let r = Renderer::new(
        &vol,
        &grey(vec![(0.0, 0.0), (255.0, 0.5)]),
        NanPolicy::Error,
    )
    .unwrap();
    // 1/64 to 64 pixels per voxel (16 voxels across a 256 image is 16 px per voxel at zoom 1).
    for zoom in [1.0 / 1024.0, 1.0 / 16.0, 1.0, 4.0] {
        let v = View::builder()
            .rotate(Axis::X, 30.0)
            .size(256, 256)
            .zoom(zoom)
            .build()
            .unwrap();
        render_checked(&r, &v, &RenderSettings::default());
    }
    for (w, h) in [(1, 1), (1, 300), (8192, 4), (3, 8192)] {
        let v = View::builder()
            .rotate(Axis::Y, 10.0)
            .size(w, h)
            .build()
            .unwrap();
        let img = render_checked(&r, &v, &RenderSettings::default());
        assert_eq!((img.width, img.height), (w, h));
    }
    // An encoding over the memory limit is refused before it is built.
    let big = volume_u8([64, 64, 64], |_, _, _| 200);
    let classify_big = || {
        Renderer::new(
            &big,
            &grey(vec![(0.0, 0.0), (255.0, 0.5)]),
            NanPolicy::Error,
        )
        .unwrap()
    };
    let rb = classify_big();
    let small = RenderSettings {
        max_memory: 100_000,
        ..Default::default()
    };
    match rb.render(&View::builder().size(8, 8).build().unwrap(), &small) {
        Err(Error::TooLarge { what, .. }) => assert!(what.contains("run-length"), "{what}"),
        other => panic!("expected TooLarge, got {other:?}"),
    }
    assert!(rb.encodings().built().is_empty());
    // So is preparing it for a turntable.
    let view8 = View::builder().size(8, 8).build().unwrap();
    match rb.prepare(std::slice::from_ref(&view8), &small) {
        Err(Error::TooLarge { what, .. }) => assert!(what.contains("run-length"), "{what}"),
        other => panic!("expected TooLarge, got {other:?}"),
    }
    assert!(rb.encodings().built().is_empty());
    // The estimate checked against the limit follows what the encoding takes (counted from
    // the classification before it is built): a limit a fifth under the built size refuses
    // it, one a fifth over lets a fresh renderer build it.
    let axes = rb
        .prepare(std::slice::from_ref(&view8), &RenderSettings::default())
        .unwrap();
    let built = rb.encodings().axis(rb.classified(), axes[0]).bytes() as u64;
    for (limit, refused) in [(built * 4 / 5, true), (built * 6 / 5, false)] {
        let fresh = classify_big();
        let s = RenderSettings {
            max_memory: limit,
            ..Default::default()
        };
        let got = fresh.prepare(std::slice::from_ref(&view8), &s);
        assert_eq!(
            matches!(got, Err(Error::TooLarge { .. })),
            refused,
            "limit {limit} for {built} built: {got:?}"
        );
    }
    // Buffers over the memory limit are refused up front with a clear error.
    let v = View::builder().size(4000, 4000).build().unwrap();
    let s = RenderSettings {
        max_memory: 1 << 20,
        ..Default::default()
    };
    match r.render(&v, &s) {
        Err(Error::TooLarge { what, .. }) => assert!(what.contains("4000x4000")),
        other => panic!("expected TooLarge, got {other:?}"),
    }
}

#[test]
#[ignore = "renders an 8192² image (1 GiB of pixels): cargo test --release -- --ignored"]
fn an_8192_square_image() {
    let vol = Phantom::Sphere.volume(16, SampleType::U8).unwrap();
    let r = Renderer::new(
        &vol,
        &grey(vec![(0.0, 0.0), (255.0, 0.5)]),
        NanPolicy::Error,
    )
    .unwrap();
    let v = View::builder()
        .rotate(Axis::Y, 10.0)
        .size(8192, 8192)
        .build()
        .unwrap();
    render_checked(&r, &v, &RenderSettings::default());
}

fn float_volume(vals: Vec<f32>, dims: [usize; 3]) -> Volume {
    Volume::new(dims, [1.0; 3], Samples::F32(vals.into())).unwrap()
}

#[test]
fn non_finite_float_voxels() {
    let dims = [8, 8, 8];
    let mut vals: Vec<f32> = (0..512).map(|i| (i % 50) as f32).collect();
    vals[3 + 8 * (2 + 8 * 5)] = f32::NAN;
    vals[100] = f32::INFINITY;
    vals[200] = f32::NEG_INFINITY;
    let vol = float_volume(vals, dims);
    let tf = grey(vec![(0.0, 0.0), (49.0, 0.8)]);
    match Renderer::new(&vol, &tf, NanPolicy::Error) {
        Err(e @ Error::NonFinite { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("3 non-finite") && m.contains("x=4, y=4, z=1"),
                "{m}"
            );
        }
        _ => panic!("expected NonFinite"),
    }
    let st = vol.stats(4);
    assert_eq!((st.min, st.max, st.non_finite), (0.0, 49.0, 3));
    for nan in [NanPolicy::Transparent, NanPolicy::Zero] {
        let r = Renderer::new(&vol, &tf, nan).unwrap();
        let v = View::builder()
            .rotate(Axis::Y, 20.0)
            .size(32, 32)
            .build()
            .unwrap();
        render_checked(&r, &v, &RenderSettings::default());
    }
}

#[test]
fn huge_magnitudes_and_full_integer_ranges_classify() {
    let vals: Vec<f32> = (0..512)
        .map(|i| {
            if i % 2 == 0 {
                -1e38
            } else {
                1e38 * (i as f32 / 512.0)
            }
        })
        .collect();
    let vol = float_volume(vals, [8, 8, 8]);
    let tf = grey(vec![(-1e38, 0.0), (1e38, 1.0)])
        .with_color(vec![(-1e38, [0.0; 3]), (1e38, [1.0; 3])])
        .unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    render_checked(
        &r,
        &View::builder()
            .rotate(Axis::X, 15.0)
            .size(24, 24)
            .build()
            .unwrap(),
        &RenderSettings::default(),
    );
    // A CT in Hounsfield units: every value −1024..3071 keeps its own class.
    let hu: Vec<i16> = (0..16 * 16 * 16)
        .map(|i| (i % 4096) as i16 - 1024)
        .collect();
    let vol = Volume::new([16, 16, 16], [1.0; 3], Samples::I16(hu.into())).unwrap();
    let tf = TransferFunction::preset(shearwarp::Preset::CtBone, -1024.0, 3071.0);
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let cv = r.classified();
    assert_eq!(cv.range(), (-1024.0, 3071.0));
    for (i, &c) in cv.scalar_classes().iter().enumerate().take(4096) {
        assert_eq!(cv.class_value(c), (i % 4096) as f64 - 1024.0);
    }
    let u16s: Vec<u16> = (0..4096).map(|i| (i * 16) as u16).collect();
    let vol = Volume::new([16, 16, 16], [1.0; 3], Samples::U16(u16s.into())).unwrap();
    let r = Renderer::new(
        &vol,
        &TransferFunction::preset(shearwarp::Preset::Grey, 0.0, 65520.0),
        NanPolicy::Error,
    )
    .unwrap();
    render_checked(
        &r,
        &View::builder().size(16, 16).build().unwrap(),
        &RenderSettings::default(),
    );
}

mod random_scenes {
    use super::*;
    use proptest::prelude::*;

    /// Renders one random scene with both renderers; returns shear-warp's RMSE against the
    /// reference after checking both (shear-warp's intermediate image before the warp's clamp).
    #[allow(clippy::too_many_arguments)]
    fn check(
        dims: [usize; 3],
        sp: [f64; 3],
        rot: [f64; 3],
        size: [usize; 2],
        zoom: f64,
        tf: [f64; 4],
        mode: usize,
        seed: usize,
    ) -> f64 {
        let mut vol = volume_u8(dims, |x, y, z| {
            ((x * 37 + y * 11 + z * 23 + seed) % 256) as u8
        });
        vol.set_spacing(sp).unwrap();
        let tf = grey(vec![(0.0, 0.0), (tf[0], tf[1]), (tf[2], tf[3])]);
        let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
        let v = View::builder()
            .rotate(Axis::Y, rot[0])
            .rotate(Axis::X, rot[1])
            .rotate(Axis::Z, rot[2])
            .size(size[0], size[1])
            .zoom(zoom)
            .build()
            .unwrap();
        let modes = [
            shearwarp::Mode::Composite,
            shearwarp::Mode::Mip,
            shearwarp::Mode::Minip,
            shearwarp::Mode::Average,
        ];
        // The seed also picks the supersampling within slices and along the ray (1 to 3 each).
        let s = RenderSettings {
            mode: modes[mode],
            supersample: 1 + seed % 3,
            slice_samples: 1 + (seed / 3) % 3,
            ..Default::default()
        };
        let img = render_checked(&r, &v, &s);
        let reference = r.raycast(&v, &s, &RayCastSettings::reference()).unwrap();
        assert!(finite(&reference));
        compare(&img, &reference).unwrap().rmse
    }

    fn scenes(cases: u32) -> ProptestConfig {
        ProptestConfig {
            cases,
            ..ProptestConfig::default()
        }
    }

    /// The stated bounds, per mode (composite, MIP, MinIP, average): shear-warp within this
    /// RMSE of the reference on any scene, set at 1.3 to 1.6 times the worst seen in 2000-case
    /// runs of both strategies below (`measure_random_scene_errors`; the figures are in
    /// docs/numerics.md).
    const BOUND: [f64; 4] = [BOUND_COMPOSITE, BOUND_MIP, BOUND_MINIP, BOUND_AVERAGE];

    const BOUND_COMPOSITE: f64 = 0.25;
    const BOUND_MIP: f64 = 0.30;
    const BOUND_MINIP: f64 = 0.32;
    const BOUND_AVERAGE: f64 = 0.18;

    /// The typical-error test's mean RMSE bounds per mode, about 1.5 times what the fixed
    /// scenes give (`measure_random_scene_errors`; docs/numerics.md).
    const MEAN_BOUND: [f64; 4] = [0.04, 0.045, 0.04, 0.015];

    /// Scenes in the typical-error test.
    const TYPICAL_CASES: u32 = 400;

    /// A random scene: dims, spacing, rotations, image size, zoom, transfer function points,
    /// mode and data seed.
    type Params = (
        [usize; 3],
        [f64; 3],
        [f64; 3],
        [usize; 2],
        f64,
        [f64; 4],
        usize,
        usize,
    );

    /// The scenes CI tests: small volumes and images.
    fn ci_scenes() -> impl Strategy<Value = Params> {
        scene(20, 0.2..3.0, 40, 0.3..3.0)
    }

    /// The long run's scenes: larger, stiffer and more anisotropic.
    fn long_scenes() -> impl Strategy<Value = Params> {
        scene(48, 0.05..20.0, 96, 0.05..8.0)
    }

    /// Random scenes: volume size below `dim`, spacing in `sp`, any view, image side below
    /// `side`, zoom in `zoom`, a two-point transfer function, a mode and a data seed.
    #[allow(clippy::type_complexity)]
    fn scene(
        dim: usize,
        sp: std::ops::Range<f64>,
        side: usize,
        zoom: std::ops::Range<f64>,
    ) -> impl Strategy<Value = Params> {
        (
            proptest::array::uniform3(1usize..dim),
            proptest::array::uniform3(sp),
            proptest::array::uniform3(-360.0f64..360.0),
            proptest::array::uniform2(1usize..side),
            zoom,
            (1.0f64..128.0, 0.0f64..1.0, 128.0f64..255.0, 0.0f64..1.0)
                .prop_map(|(a, b, c, d)| [a, b, c, d]),
            0usize..4,
            0usize..256,
        )
    }

    proptest! {
        #![proptest_config(scenes(48))]
        #[test]
        fn random_scenes_are_finite_bounded_and_near_the_reference(
            (dims, sp, rot, size, zoom, tf, mode, seed) in ci_scenes()
        ) {
            let e = check(dims, sp, rot, size, zoom, tf, mode, seed);
            prop_assert!(e < BOUND[mode], "mode {} RMSE {}", mode, e);
        }
    }

    proptest! {
        #![proptest_config(scenes(2000))]
        #[test]
        #[ignore = "long run: cargo test --release --test stability -- --ignored long_random"]
        fn long_random_scenes(
            (dims, sp, rot, size, zoom, tf, mode, seed) in long_scenes()
        ) {
            let e = check(dims, sp, rot, size, zoom, tf, mode, seed);
            prop_assert!(e < BOUND[mode], "mode {} RMSE {}", mode, e);
        }
    }

    /// Shear-warp's RMSE against the reference, with the scene's mode, on `cases` scenes of
    /// `strategy`; from a fixed seed when `fixed` (the same scenes every run).
    fn errors<S>(strategy: S, cases: u32, fixed: bool) -> Vec<(usize, f64)>
    where
        S: Strategy<Value = Params>,
    {
        use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
        use std::sync::Mutex;
        let config = Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        };
        let mut runner = if fixed {
            TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha))
        } else {
            TestRunner::new(config)
        };
        let out = Mutex::new(Vec::new());
        runner
            .run(&strategy, |(dims, sp, rot, size, zoom, tf, mode, seed)| {
                let e = check(dims, sp, rot, size, zoom, tf, mode, seed);
                out.lock().unwrap().push((mode, e));
                Ok(())
            })
            .unwrap();
        out.into_inner().unwrap()
    }

    /// Per mode: the largest and the mean of `errors`.
    fn worst_and_mean(errors: &[(usize, f64)]) -> [(f64, f64); 4] {
        std::array::from_fn(|m| {
            let e: Vec<f64> = errors.iter().filter(|x| x.0 == m).map(|x| x.1).collect();
            let worst = e.iter().copied().fold(0.0, f64::max);
            (worst, e.iter().sum::<f64>() / e.len().max(1) as f64)
        })
    }

    /// The typical error per mode, on a fixed set of scenes (the same every run): the mean
    /// RMSE of each mode within [`MEAN_BOUND`], so that a regression of the common case fails
    /// even where the per-scene bound, set by the rare worst case, would let it pass.
    #[test]
    fn typical_errors_per_mode_stay_at_their_measured_level() {
        let e = errors(ci_scenes(), TYPICAL_CASES, true);
        for (m, (worst, mean)) in worst_and_mean(&e).into_iter().enumerate() {
            assert!(worst < BOUND[m], "mode {m}: worst RMSE {worst}");
            assert!(mean < MEAN_BOUND[m], "mode {m}: mean RMSE {mean}");
        }
    }

    /// The worst and mean RMSE per mode: 2000 random scenes of each strategy, and the fixed
    /// scenes of the typical-error test (what the bounds are set from): `cargo test
    /// --release --test stability -- --ignored measure_random_scene_errors --nocapture`.
    #[test]
    #[ignore = "measurement: prints the worst and mean error per mode"]
    fn measure_random_scene_errors() {
        let runs = [
            ("ci, 2000 random", errors(ci_scenes(), 2000, false)),
            ("long, 2000 random", errors(long_scenes(), 2000, false)),
            ("ci, fixed", errors(ci_scenes(), TYPICAL_CASES, true)),
        ];
        for (name, e) in runs {
            let w = worst_and_mean(&e);
            let names = ["composite", "mip", "minip", "average"];
            let cells: Vec<String> = (0..4)
                .map(|m| format!("{} worst {:.4} mean {:.4}", names[m], w[m].0, w[m].1))
                .collect();
            println!("{name}: {}", cells.join("; "));
        }
    }
}
