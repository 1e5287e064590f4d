//! Rendering against analytic answers: constant slabs, MIP, averages, and rotations.

mod common;
use common::volume_u8;
use shearwarp::composite::project_values;
use shearwarp::transfer::correct_opacity;
use shearwarp::{
    Axis, Interp, Mode, NanPolicy, Phantom, RenderSettings, Renderer, TransferFunction, View,
    Volume,
};

fn grey_tf() -> TransferFunction {
    TransferFunction::new(
        vec![(0.0, 0.0), (255.0, 1.0)],
        vec![(0.0, [0.0; 3]), (255.0, [1.0; 3])],
    )
    .unwrap()
}

fn transparent_bg() -> RenderSettings {
    RenderSettings {
        background: [0.0; 4],
        ..Default::default()
    }
}

#[test]
fn constant_slab_opacity_is_one_minus_transmittance_to_the_n() {
    for (spacing, interp) in [
        ([1.0, 1.0, 1.0], Interp::Bilinear),
        ([1.0, 1.0, 2.5], Interp::Bilinear),
        ([1.0, 1.0, 1.0], Interp::Nearest),
    ] {
        let n = 12;
        let mut vol = volume_u8([20, 20, n], |_, _, _| 40);
        vol.set_spacing(spacing).unwrap();
        let tf = grey_tf();
        let alpha = tf.opacity(40.0);
        let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
        let view = View::builder().size(37, 37).zoom(0.5).build().unwrap();
        let settings = RenderSettings {
            interp,
            ..transparent_bg()
        };
        let img = r.render(&view, &settings).unwrap();
        let corrected = correct_opacity(alpha, spacing[2] / spacing[0]);
        let want = 1.0 - (1.0 - corrected).powi(n as i32);
        // Pixels whose centres project at least 1.5 voxels inside the slab's footprint.
        let f = r.factorize(&view).unwrap();
        let lo = f.view_matrix * glam::DVec4::new(1.5, 1.5, 0.0, 1.0);
        let hi = f.view_matrix * glam::DVec4::new(17.5, 17.5, 0.0, 1.0);
        let mut checked = 0;
        for y in lo.y.ceil() as usize..=hi.y.floor() as usize {
            for x in lo.x.ceil() as usize..=hi.x.floor() as usize {
                let a = img.get(x, y)[3] as f64;
                assert!(
                    (a - want).abs() < 1e-5,
                    "pixel ({x},{y}) opacity {a}, want {want}"
                );
                checked += 1;
            }
        }
        assert!(checked >= 64, "only {checked} pixels checked");
        // Outside the footprint: nothing.
        assert_eq!(img.get(0, 0), [0.0; 4]);
    }
}

#[test]
fn early_termination_stops_at_the_threshold() {
    let vol = volume_u8([16, 16, 40], |_, _, _| 128);
    let tf = grey_tf();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let view = View::builder().size(16, 16).build().unwrap();
    let full = r.render(&view, &transparent_bg()).unwrap();
    let early = r
        .render(
            &view,
            &RenderSettings {
                max_opacity: 0.9,
                ..transparent_bg()
            },
        )
        .unwrap();
    let (af, ae) = (full.get(8, 8)[3], early.get(8, 8)[3]);
    let a1 = 128.0f32 / 255.0;
    // The ray stops at the first sample that reaches 0.9: one sample past it at most.
    assert!(
        ae >= 0.9 && ae < 1.0 - (1.0 - 0.9) * (1.0 - a1) + 1e-6,
        "{ae}"
    );
    assert!(af > ae);
}

#[test]
fn mip_of_one_bright_voxel_lands_on_its_pixel() {
    // 32³ volume, 32² image, zoom 1: voxel (i, j) projects exactly onto pixel (i, j).
    let (bx, by, bz) = (9, 21, 13);
    let vol = volume_u8(
        [32; 3],
        |x, y, z| if (x, y, z) == (bx, by, bz) { 200 } else { 0 },
    );
    let r = Renderer::new(&vol, &grey_tf(), NanPolicy::Error).unwrap();
    let view = View::builder().size(32, 32).build().unwrap();
    let f = r.factorize(&view).unwrap();
    assert!(f.warp_is_identity());
    let vals = project_values(r.classified(), &f, Mode::Mip, Interp::Bilinear);
    for y in 0..32 {
        for x in 0..32 {
            let v = vals.get(x, y)[0];
            let want = if (x, y) == (bx, by) { 200.0 } else { 0.0 };
            assert_eq!(v, want, "pixel ({x},{y})");
        }
    }
    let img = r
        .render(
            &view,
            &RenderSettings {
                mode: Mode::Mip,
                ..transparent_bg()
            },
        )
        .unwrap();
    let p = img.get(bx, by);
    assert!((p[0] - 200.0 / 255.0).abs() < 1e-6 && p[3] == 1.0, "{p:?}");
    // Rotated: the brightest pixel is the one nearest the voxel's projection.
    let view = View::builder()
        .rotate(Axis::Y, 33.0)
        .rotate(Axis::X, -20.0)
        .size(64, 64)
        .build()
        .unwrap();
    let img = r
        .render(
            &view,
            &RenderSettings {
                mode: Mode::Mip,
                ..transparent_bg()
            },
        )
        .unwrap();
    let f = r.factorize(&view).unwrap();
    let c = f.view_matrix * glam::DVec4::new(bx as f64, by as f64, bz as f64, 1.0);
    let (mut best, mut at) = (-1.0, (0, 0));
    for y in 0..64 {
        for x in 0..64 {
            if img.get(x, y)[0] > best {
                best = img.get(x, y)[0];
                at = (x, y);
            }
        }
    }
    assert!(
        (at.0 as f64 - c.x).abs() <= 1.0 && (at.1 as f64 - c.y).abs() <= 1.0,
        "brightest at {at:?}, voxel projects to ({}, {})",
        c.x,
        c.y
    );
}

#[test]
fn average_of_a_ramp_along_the_view_axis_is_its_mean() {
    let vol = volume_u8([24, 24, 20], |_, _, z| (z * 10) as u8);
    let r = Renderer::new(&vol, &grey_tf(), NanPolicy::Error).unwrap();
    let view = View::builder().size(24, 24).build().unwrap();
    let f = r.factorize(&view).unwrap();
    for interp in [Interp::Bilinear, Interp::Nearest] {
        let vals = project_values(r.classified(), &f, Mode::Average, interp);
        let mean = 10.0 * 19.0 / 2.0;
        for y in 0..24 {
            for x in 0..24 {
                let v = vals.get(x, y)[0];
                assert!((v - mean).abs() < 1e-4, "({x},{y}) = {v}, want {mean}");
            }
        }
        // MinIP and MIP give the ramp's ends.
        let lo = project_values(r.classified(), &f, Mode::Minip, interp);
        let hi = project_values(r.classified(), &f, Mode::Mip, interp);
        assert_eq!(lo.get(5, 5)[0], 0.0);
        assert_eq!(hi.get(5, 5)[0], 190.0);
    }
}

fn blob(n: usize) -> Volume {
    // An asymmetric object so that rotations and mirrors show.
    volume_u8([n; 3], |x, y, z| {
        let (fx, fy, fz) = (
            x as f64 / n as f64,
            y as f64 / n as f64,
            z as f64 / n as f64,
        );
        let v = 60.0 + 120.0 * fx * fx + 70.0 * fy * (1.0 - fz) + 40.0 * (fx * fz * 12.0).sin();
        if (fx - 0.4).powi(2) + (fy - 0.55).powi(2) + (fz - 0.5).powi(2) < 0.08 {
            v.clamp(0.0, 255.0) as u8
        } else {
            0
        }
    })
}

#[test]
fn rotating_the_view_90_degrees_about_its_axis_rotates_the_image() {
    let n = 24;
    let r = Renderer::new(&blob(n), &grey_tf(), NanPolicy::Error).unwrap();
    let base = View::builder().size(n, n).build().unwrap();
    let s = transparent_bg();
    let a = r.render(&base, &s).unwrap();
    let b = r.render(&base.rotated(Axis::Z, 90.0), &s).unwrap();
    // Pixel p shows object (p − n/2)/n. VolPack's 90° about z maps object (x, y) to (y, −x),
    // so pixel (px, py) moves to (py, n − px); the blob stays clear of row and column 0.
    let mut nonzero = 0;
    for py in 0..n {
        for px in 1..n {
            let (p, q) = (a.get(px, py), b.get(py, n - px));
            for c in 0..4 {
                assert!((p[c] - q[c]).abs() < 1e-5, "({px},{py}) {p:?} vs {q:?}");
            }
            nonzero += (p[3] > 0.01) as usize;
        }
    }
    assert!(nonzero > 50);
}

#[test]
fn rotating_the_data_and_the_view_back_gives_the_same_image() {
    // V'(x', y', z') = V(n−z', y', x') is V turned a quarter about the axis through voxel
    // n/2 (the origin of object space); viewing it through VolPack's 90° about y must match V
    // through the identity, although it composites along x instead of z.
    let n = 20;
    let v = blob(n);
    let w = volume_u8([n; 3], |x, y, z| match v.samples() {
        shearwarp::Samples::U8(s) if z > 0 => s[v.index(n - z, y, x)],
        _ => 0,
    });
    let tf = grey_tf();
    let s = transparent_bg();
    for interp in [Interp::Bilinear, Interp::Nearest] {
        let s = RenderSettings {
            interp,
            ..s.clone()
        };
        let a = Renderer::new(&v, &tf, NanPolicy::Error)
            .unwrap()
            .render(&View::builder().size(n, n).build().unwrap(), &s)
            .unwrap();
        let rw = Renderer::new(&w, &tf, NanPolicy::Error).unwrap();
        let view = View::builder()
            .rotate(Axis::Y, 90.0)
            .size(n, n)
            .build()
            .unwrap();
        assert_eq!(rw.factorize(&view).unwrap().axis, 0);
        let b = rw.render(&view, &s).unwrap();
        for (i, (p, q)) in a.data.iter().zip(&b.data).enumerate() {
            for c in 0..4 {
                assert!((p[c] - q[c]).abs() < 1e-5, "pixel {i}: {p:?} vs {q:?}");
            }
        }
    }
}

#[test]
fn every_pixel_is_finite_and_in_range_for_many_views() {
    let r = Renderer::new(&blob(17), &grey_tf(), NanPolicy::Error).unwrap();
    let mut rng = common::Rng(99);
    for mode in [Mode::Composite, Mode::Mip, Mode::Minip, Mode::Average] {
        for _ in 0..20 {
            let view = View::builder()
                .rotate(Axis::Y, rng.range(-180.0, 180.0))
                .rotate(Axis::X, rng.range(-180.0, 180.0))
                .size(rng.usize(1, 50), rng.usize(1, 50))
                .zoom(rng.range(0.2, 4.0))
                .build()
                .unwrap();
            let img = r
                .render(
                    &view,
                    &RenderSettings {
                        mode,
                        ..Default::default()
                    },
                )
                .unwrap();
            for p in &img.data {
                assert!(p
                    .iter()
                    .all(|c| c.is_finite() && (-1e-6..=1.0 + 1e-6).contains(c)));
            }
        }
    }
}

#[test]
fn two_d_classification_follows_its_definition_voxel_by_voxel() {
    // Opacity = tf(value) · ramp(|∇f|), quantised to 1/255 (round half up), empty at or under
    // the minimum opacity. Random values, so gradients fall before, on and past the ramp.
    let mut rng = common::Rng(0x9e37_79b9_7f4a_7c15);
    let dims = [19, 14, 9];
    let vals: Vec<u8> = (0..dims.iter().product::<usize>())
        .map(|_| rng.usize(0, 60) as u8)
        .collect();
    let vol = volume_u8(dims, |x, y, z| vals[x + dims[0] * (y + dims[1] * z)]);
    let tf = TransferFunction::new(
        vec![(0.0, 0.0), (24.0, 1.0), (255.0, 1.0)],
        vec![(0.0, [1.0; 3])],
    )
    .unwrap()
    .with_gradient_opacity(vec![(4.0, 0.0), (12.0, 0.5), (20.0, 1.0)])
    .unwrap()
    .with_min_opacity(0.05)
    .unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let cv = r.classified();
    let classes = cv.voxels(Mode::Composite).classes();
    let (mut before, mut inside, mut past) = (0, 0, 0);
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let idx = x + dims[0] * (y + dims[1] * z);
                let f = |dx: isize, dy: isize, dz: isize| {
                    let (a, b, c) = (x as isize + dx, y as isize + dy, z as isize + dz);
                    vals[a as usize + dims[0] * (b as usize + dims[1] * c as usize)] as f32
                };
                let edge = [x, y, z]
                    .iter()
                    .zip(dims)
                    .any(|(&p, n)| p == 0 || p + 1 >= n);
                let g = if edge {
                    [0.0f32; 3]
                } else {
                    [
                        (f(1, 0, 0) - f(-1, 0, 0)) * 0.5,
                        (f(0, 1, 0) - f(0, -1, 0)) * 0.5,
                        (f(0, 0, 1) - f(0, 0, -1)) * 0.5,
                    ]
                };
                let mag = ((g[0] * g[0] + g[1] * g[1] + g[2] * g[2]) as f64).sqrt();
                match mag {
                    m if m <= 4.0 => before += 1,
                    m if m <= 20.0 => inside += 1,
                    _ => past += 1,
                }
                let a = tf.opacity(vals[idx] as f64) * tf.gradient_factor(mag);
                let want = if a <= 0.05 {
                    0.0
                } else {
                    ((a * 255.0 + 0.5) as i32).clamp(1, 255) as f64 / 255.0
                };
                let got = cv.class_alpha(classes[idx]);
                assert!(
                    (got - want).abs() < 1e-12,
                    "voxel {x},{y},{z}: {got} vs {want}"
                );
            }
        }
    }
    assert!(
        before > 0 && inside > 0 && past > 0,
        "{before} {inside} {past}"
    );
}

/// A smooth blob with a soft opacity ramp, lit, for the supersampling tests; empty on its two
/// outer voxel layers, so that no sample between the outer slice and the volume's face sees
/// anything.
fn supersample_scene() -> (Renderer, RenderSettings) {
    let ml = Phantom::MarschnerLobb
        .volume(24, shearwarp::SampleType::U8)
        .unwrap();
    let vol = volume_u8([24; 3], |x, y, z| {
        if [x, y, z].iter().all(|c| (2..22).contains(c)) {
            ml.value(x, y, z) as u8
        } else {
            0
        }
    });
    let tf = TransferFunction::new(
        vec![(0.0, 0.0), (110.0, 0.0), (160.0, 0.5), (255.0, 0.5)],
        vec![(0.0, [1.0; 3])],
    )
    .unwrap();
    let r = Renderer::new(
        &vol,
        &tf,
        shearwarp::ClassifyOptions {
            nan: NanPolicy::Error,
            shading: true,
            max_memory: None,
        },
    )
    .unwrap();
    let s = RenderSettings {
        lighting: Some(shearwarp::Lighting {
            lights: vec![shearwarp::Light {
                direction: [0.3, 0.3, 1.0],
                color: [1.0; 3],
            }],
            material: Default::default(),
            two_sided: false,
        }),
        ..RenderSettings::default()
    };
    (r, s)
}

#[test]
fn supersampled_phase_zero_is_the_plain_intermediate_image_shifted_by_one_pixel() {
    let (r, s) = supersample_scene();
    let view = View::builder()
        .rotate(Axis::Y, 27.0)
        .rotate(Axis::X, -14.0)
        .size(96, 96)
        .build()
        .unwrap();
    let f = r.factorize(&view).unwrap();
    let plain = r.intermediate(&f, &s).unwrap();
    for ss in [2, 3] {
        let fine = r
            .intermediate(
                &f,
                &RenderSettings {
                    supersample: ss,
                    ..s.clone()
                },
            )
            .unwrap();
        assert_eq!(
            (fine.width, fine.height),
            ((plain.width + 1) * ss, (plain.height + 1) * ss)
        );
        let mut nonzero = 0;
        for v in 0..=plain.height {
            for u in 0..=plain.width {
                let got = fine.get(u * ss, v * ss);
                let want = if u == 0 || v == 0 || u > plain.width || v > plain.height {
                    [0.0; 4]
                } else {
                    plain.get(u - 1, v - 1)
                };
                assert_eq!(got, want, "s {ss} pixel ({u}, {v})");
                nonzero += (want[3] > 0.0) as usize;
            }
        }
        assert!(nonzero > 100);
        // The warp of the fine image lands where the plain one does: same silhouette.
        let a = r.render(&view, &s).unwrap();
        let b = r
            .render(
                &view,
                &RenderSettings {
                    supersample: ss,
                    ..s.clone()
                },
            )
            .unwrap();
        let e = shearwarp::metrics::compare(&a, &b).unwrap();
        assert!(e.rmse < 0.05, "s {ss}: {e:?}");
    }
}

#[test]
fn supersampling_a_magnified_view_moves_shear_warp_toward_the_reference() {
    let (r, s) = supersample_scene();
    // 24 voxels onto 192 pixels: 8 pixels per voxel.
    for view in [
        View::builder().size(192, 192).build().unwrap(),
        View::builder()
            .rotate(Axis::Y, 33.0)
            .rotate(Axis::X, 21.0)
            .size(192, 192)
            .build()
            .unwrap(),
    ] {
        let reference = r
            .raycast(&view, &s, &shearwarp::RayCastSettings::reference())
            .unwrap();
        // Finer within slices and along the ray together.
        let err = |ss: usize| {
            let img = r
                .render(
                    &view,
                    &RenderSettings {
                        supersample: ss,
                        slice_samples: ss,
                        ..s.clone()
                    },
                )
                .unwrap();
            shearwarp::metrics::compare(&img, &reference).unwrap().rmse
        };
        let (e1, e2, e4) = (err(1), err(2), err(4));
        assert!(e2 < e1 && e4 < e2, "rmse s=1 {e1}, s=2 {e2}, s=4 {e4}");
    }
}

#[test]
fn supersampled_shear_warp_at_an_axis_view_samples_where_the_ray_caster_does() {
    // Axis-aligned, 4 pixels per voxel: supersampled 4× within slices, every final pixel has
    // its own intermediate sample; with m samples per slice spacing the planes fall where the
    // ray caster's samples at step 1/m do, including those beyond the outer slices. The two
    // then composite the same trilinear samples. The volume is translucent and dense up to
    // its faces, so that the planes beyond the outer slices count.
    let vol = Phantom::MarschnerLobb
        .volume(24, shearwarp::SampleType::U8)
        .unwrap();
    let tf = TransferFunction::new(vec![(0.0, 0.0), (255.0, 0.3)], vec![(0.0, [1.0; 3])]).unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let s = RenderSettings::default();
    let view = View::builder().size(96, 96).build().unwrap();
    for m in [1, 2, 3] {
        let sw = r
            .render(
                &view,
                &RenderSettings {
                    supersample: 4,
                    slice_samples: m,
                    ..s.clone()
                },
            )
            .unwrap();
        let rc = r
            .raycast(
                &view,
                &s,
                &shearwarp::RayCastSettings {
                    interp: Interp::Bilinear,
                    step: 1.0 / m as f64,
                    early_termination: false,
                    precision: shearwarp::Precision::F64,
                    preintegrated: false,
                },
            )
            .unwrap();
        let e = shearwarp::metrics::compare(&sw, &rc).unwrap();
        assert!(e.max_abs < 2e-3, "m {m}: {e:?}");
        let plain = r.render(&view, &s).unwrap();
        let e0 = shearwarp::metrics::compare(&plain, &rc).unwrap();
        assert!(e0.rmse > 20.0 * e.rmse.max(1e-6), "m {m}: {e0:?} vs {e:?}");
    }
}

#[test]
fn gradients_at_the_closed_end_of_the_ramp_are_empty_and_just_past_it_are_not() {
    // f = c·(x + y) + 10 along x and y (exact central differences: |∇f| = c·√2, 2c² squared)
    // against a ramp closed up to √50 (squared 50): c = 5 lies on the closed end (empty),
    // c = 6 just past it (visible) — in whole rows of interior blocks too.
    let tf = TransferFunction::new(vec![(0.0, 1.0), (255.0, 1.0)], vec![(0.0, [1.0; 3])])
        .unwrap()
        .with_gradient_opacity(vec![(0.0, 0.0), (50f64.sqrt(), 0.0), (40.0, 1.0)])
        .unwrap()
        .with_min_opacity(0.01)
        .unwrap();
    let dims = [20, 20, 20];
    for (c, visible) in [(4usize, false), (5, false), (6, true)] {
        let vol = volume_u8(dims, |x, y, _| (c * (x + y) + 10) as u8);
        let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
        // Outside the volume every voxel is empty (the scalar classes are dense: x = 20 would
        // otherwise read voxel (0, y + 1, z)).
        let scalar = r.classified().voxels(Mode::Mip);
        assert_ne!(scalar.class(dims[0] - 1, 5, 5), 0);
        assert_eq!(scalar.class(dims[0], 5, 5), 0);
        assert_eq!(scalar.get(3, dims[1], 5, true), (0, 0));
        let vox = r.classified().voxels(Mode::Composite);
        for z in 1..dims[2] - 1 {
            for y in 1..dims[1] - 1 {
                for x in 1..dims[0] - 1 {
                    assert_eq!(
                        vox.class(x, y, z) != 0,
                        visible,
                        "c = {c}, voxel ({x}, {y}, {z})"
                    );
                }
            }
        }
    }
}

/// The 8-bit pixels the warp writes directly are the float image's pixels converted
/// afterwards, bit for bit: grey luminance and straight RGBA, for rotated views (the warp's
/// interior runs and row ends), an identity warp (the copy), a background and grey and colour
/// intermediate images; and the conversion is the plain rounding formula.
#[test]
fn eight_bit_frames_are_the_float_frames_converted() {
    use shearwarp::output::unit_to_u8;
    use shearwarp::warp::FinalPixel;
    let reference = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    // Every float within 300 ulps of each rounding boundary (k + 0.5) / 255 and of each
    // level k / 255, and a sweep over [0, 1].
    let mut checked = 0;
    for k in 0..=255u32 {
        for c in [(k as f32 + 0.5) / 255.0, k as f32 / 255.0] {
            for d in -300i32..=300 {
                let x = f32::from_bits(c.to_bits().wrapping_add_signed(d));
                assert_eq!(unit_to_u8(x), reference(x), "{x}");
                checked += 1;
            }
        }
    }
    for i in 0..=1_000_000 {
        let x = i as f32 / 1e6 * 1.02 - 0.01;
        assert_eq!(unit_to_u8(x), reference(x), "{x}");
    }
    assert!(checked > 300_000);
    for v in [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        2.0,
        -3.0,
        0.5 / 255.0,
    ] {
        assert_eq!(unit_to_u8(v), reference(v), "{v}");
    }
    let colour = TransferFunction::new(
        vec![(0.0, 0.0), (255.0, 0.9)],
        vec![(0.0, [1.0, 0.2, 0.1]), (255.0, [0.1, 0.5, 1.0])],
    )
    .unwrap();
    let vol = blob(21);
    let mut grey_seen = false;
    for tf in [grey_tf(), colour] {
        let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
        for (bg, views) in [
            (
                [0.0; 4],
                vec![View::builder().size(21, 21).build().unwrap()],
            ),
            (
                [0.2, 0.3, 0.4, 1.0],
                vec![
                    View::builder()
                        .rotate(Axis::Y, 37.0)
                        .rotate(Axis::X, -20.0)
                        .size(40, 33)
                        .zoom(1.3)
                        .build()
                        .unwrap(),
                    View::builder()
                        .rotate(Axis::Z, 200.0)
                        .size(17, 29)
                        .zoom(0.6)
                        .build()
                        .unwrap(),
                ],
            ),
        ] {
            let s = RenderSettings {
                background: bg,
                ..Default::default()
            };
            for v in &views {
                let f = r.render(v, &s).unwrap();
                grey_seen |= r
                    .intermediate(&r.factorize(v).unwrap(), &s)
                    .unwrap()
                    .is_grey();
                let g = r.render_as::<u8>(v, &s).unwrap();
                let c = r.render_as::<[u8; 4]>(v, &s).unwrap();
                assert_eq!(
                    (g.width, g.height, c.width, c.height),
                    (f.width, f.height, f.width, f.height)
                );
                assert_eq!(g, f.convert::<u8>());
                assert_eq!(c, f.convert::<[u8; 4]>());
                let mut lit = 0;
                for (i, p) in f.data.iter().enumerate() {
                    let straight = shearwarp::output::unpremultiply(*p).map(reference);
                    assert_eq!(c.data[i], straight, "pixel {i}");
                    assert_eq!(g.data[i], reference(shearwarp::output::luminance(*p)));
                    assert_eq!(<[u8; 4]>::from_rgba(*p), straight);
                    lit += usize::from((1..255).contains(&g.data[i]));
                }
                assert!(lit > 20, "too few pixels between black and white: {lit}");
            }
        }
    }
    assert!(grey_seen, "no grey intermediate image was exercised");
}

/// `save_image` takes every pixel type the renderer returns: 8-bit RGBA and grey from
/// `render_as` write the same PNG as the float image would, 16-bit PNGs of them hold the
/// values times 257, and EXR holds them as floats.
#[test]
fn save_image_takes_every_rendered_pixel_type() {
    use shearwarp::{save_image, Bits};
    let vol = shearwarp::Phantom::Sphere
        .volume(24, shearwarp::SampleType::U8)
        .unwrap();
    let r = Renderer::new(&vol, &grey_tf(), shearwarp::NanPolicy::Error).unwrap();
    let view = View::builder().size(40, 30).build().unwrap();
    let s = RenderSettings::default();
    let dir = std::env::temp_dir().join(format!("shearwarp-save-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = r.render(&view, &s).unwrap();
    let rgba = r.render_as::<[u8; 4]>(&view, &s).unwrap();
    let grey = r.render_as::<u8>(&view, &s).unwrap();
    let read = |name: &str| std::fs::read(dir.join(name)).unwrap();
    save_image(&f, &dir.join("f.png"), Bits::Eight).unwrap();
    save_image(&rgba, &dir.join("b.png"), Bits::Eight).unwrap();
    assert_eq!(read("f.png"), read("b.png"));
    shearwarp::output::save_grey(&f, &dir.join("fg.png"), Bits::Eight).unwrap();
    save_image(&grey, &dir.join("g.png"), Bits::Eight).unwrap();
    assert_eq!(read("fg.png"), read("g.png"));
    save_image(&rgba, &dir.join("b16.png"), Bits::Sixteen).unwrap();
    let b16 = image::open(dir.join("b16.png")).unwrap().to_rgba16();
    for (p, q) in b16.pixels().zip(rgba.data.iter()) {
        assert_eq!(p.0, q.map(|c| c as u16 * 257));
    }
    save_image(&grey, &dir.join("g.exr"), Bits::Eight).unwrap();
    let exr = exr::prelude::read_first_rgba_layer_from_file(
        dir.join("g.exr"),
        |res, _| vec![[0f32; 4]; res.width() * res.height()],
        |px: &mut Vec<[f32; 4]>, pos, (r, g, b, a): (f32, f32, f32, f32)| {
            px[pos.y() * 40 + pos.x()] = [r, g, b, a];
        },
    )
    .unwrap();
    let px = &exr.layer_data.channel_data.pixels;
    for (p, &g) in px.iter().zip(grey.data.iter()) {
        assert!((p[0] - g as f32 / 255.0).abs() < 1e-6 && p[3] == 1.0);
    }
}

#[test]
fn the_encoding_estimate_is_close_to_what_is_built() {
    // Solid, surface-like (gradient opacity, shaded), smooth and noisy volumes, every axis.
    let demo = shearwarp::Scene::demo();
    let (_, shaded) = demo.renderer().unwrap();
    let sphere = Phantom::Sphere
        .volume(48, shearwarp::SampleType::U8)
        .unwrap();
    let ml = Phantom::MarschnerLobb
        .volume(48, shearwarp::SampleType::U8)
        .unwrap();
    let noise = common::volume_u8([40, 36, 30], |x, y, z| {
        let mut h = ((x * 73856093) ^ (y * 19349663) ^ (z * 83492791)) as u64;
        h ^= h >> 13;
        h = h.wrapping_mul(0x5bd1e995);
        (h >> 7) as u8
    });
    let ramp = TransferFunction::new(
        vec![(0.0, 0.0), (100.0, 0.0), (255.0, 0.8)],
        vec![(0.0, [1.0; 3])],
    )
    .unwrap();
    let renderers = [
        ("demo", shaded),
        (
            "sphere",
            Renderer::new(&sphere, &grey_tf(), NanPolicy::Error).unwrap(),
        ),
        (
            "marschner-lobb",
            Renderer::new(&ml, &ramp, NanPolicy::Error).unwrap(),
        ),
        (
            "noise",
            Renderer::new(&noise, &ramp, NanPolicy::Error).unwrap(),
        ),
    ];
    for (name, r) in &renderers {
        for axis in 0..3 {
            let built = r.encodings().axis(r.classified(), axis).bytes() as f64;
            let est = r.encoding_estimate(axis) as f64;
            // Within 15% (the pair runs joined across short gaps are the difference).
            assert!(
                est >= built * 0.85 && est <= built * 1.15,
                "{name} axis {axis}: estimate {est} for {built} built"
            );
        }
    }
}

#[test]
fn preparing_reports_the_encodings_progress_up_to_one_and_builds_what_rendering_reads() {
    use std::sync::Mutex;
    let vol = volume_u8([40, 36, 70], |x, y, z| {
        ((x * 7 + y * 3 + z * 5) % 256) as u8
    });
    let tf = common::blue_gold();
    let views = [
        View::builder().size(48, 48).build().unwrap(),
        View::builder()
            .size(48, 48)
            .rotate(Axis::Y, 80.0)
            .build()
            .unwrap(),
    ];
    let settings = RenderSettings::default();
    let seen = Mutex::new(Vec::new());
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let axes = r
        .prepare_with_progress(&views, &settings, &|f| seen.lock().unwrap().push(f))
        .unwrap();
    assert_eq!(axes.len(), 2, "two principal axes");
    let seen = seen.into_inner().unwrap();
    // Slice groups and slices of both axes: many reports, each a fraction, ending at one.
    assert!(seen.len() > 4, "{seen:?}");
    assert!(seen.iter().all(|f| (0.0..=1.0).contains(f)), "{seen:?}");
    assert_eq!(seen.iter().cloned().fold(0.0, f64::max), 1.0);
    assert!(
        seen.iter().any(|&f| f > 0.0 && f < 0.5),
        "the first axis reports on the way"
    );
    // The encodings built with progress are the ones frames read: the same images as a
    // renderer that encodes on the first frame.
    let fresh = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    for v in &views {
        assert_eq!(
            r.render(v, &settings).unwrap().data,
            fresh.render(v, &settings).unwrap().data
        );
    }
}
