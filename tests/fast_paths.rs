//! The fast paths: run-length encoding, opaque-pixel skipping, parallel bands and the
//! identity warp must not change the image.

mod common;
use common::volume_u8;
use shearwarp::rle::RUN_GAP;
use shearwarp::Interp;
use shearwarp::{
    Axis, ClassifyOptions, Mode, NanPolicy, Phantom, Precision, RayCastSettings, RenderSettings,
    Renderer, SampleType, Scene, TransferFunction, View,
};

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

/// The built-in demo (VolPack's scene on brainsmall): its volume, renderer and settings.
fn demo() -> (shearwarp::Volume, Scene, Renderer, RenderSettings) {
    let sc = Scene::demo();
    let (vol, r) = sc.renderer().unwrap();
    let base = sc.settings().unwrap();
    (vol, sc, r, base)
}

#[test]
fn output_is_bitwise_identical_for_one_and_two_threads() {
    let (vol, sc, r, base) = demo();
    let rgb = TransferFunction::new(
        vec![(0.0, 0.0), (40.0, 0.0), (120.0, 0.5)],
        vec![(0.0, [1.0, 0.2, 0.1]), (200.0, [0.1, 0.5, 1.0])],
    )
    .unwrap();
    let r2 = Renderer::new(&vol, &rgb, NanPolicy::Error).unwrap();
    for (i, view) in sc
        .views()
        .unwrap()
        .into_iter()
        .chain([
            View::builder()
                .rotate(Axis::X, 45.0)
                .size(300, 200)
                .build()
                .unwrap(),
            View::builder()
                .rotate(Axis::Z, 10.0)
                .rotate(Axis::Y, -70.0)
                .size(128, 128)
                .build()
                .unwrap(),
        ])
        .enumerate()
    {
        for (renderer, settings) in [
            (&r, base.clone()),
            (
                &r2,
                RenderSettings {
                    max_opacity: 0.9,
                    ..Default::default()
                },
            ),
            (
                &r2,
                RenderSettings {
                    mode: Mode::Mip,
                    ..Default::default()
                },
            ),
            (
                &r,
                RenderSettings {
                    interp: Interp::Nearest,
                    ..base.clone()
                },
            ),
            (
                &r2,
                RenderSettings {
                    supersample: 2,
                    slice_samples: 3,
                    max_opacity: 0.95,
                    ..Default::default()
                },
            ),
            (
                &r,
                RenderSettings {
                    interp: Interp::Nearest,
                    slice_samples: 2,
                    ..base.clone()
                },
            ),
        ] {
            let one = in_pool(1, || renderer.render(&view, &settings).unwrap());
            let two = in_pool(2, || renderer.render(&view, &settings).unwrap());
            assert!(one.data == two.data, "view {i}: 1 and 2 threads differ");
            let rc = RayCastSettings {
                step: 0.5,
                ..RayCastSettings::reference()
            };
            let one = in_pool(1, || renderer.raycast(&view, &settings, &rc).unwrap());
            let two = in_pool(2, || renderer.raycast(&view, &settings, &rc).unwrap());
            assert!(
                one.data == two.data,
                "view {i}: ray caster, 1 and 2 threads differ"
            );
        }
    }
}

#[test]
fn the_run_length_encoding_holds_exactly_the_non_transparent_voxels() {
    // A box of unequal sides (cut from a phantom), so that mixing up axes shows.
    let ml = Phantom::MarschnerLobb.volume(41, SampleType::U8).unwrap();
    // Pair runs joined across a gap (checked below to happen).
    let mut joined = 0usize;
    let dims = [37, 23, 11];
    let mut cut = Vec::with_capacity(dims.iter().product());
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                cut.push(ml.value(x + 2, y + 9, z + 15) as u8);
            }
        }
    }
    let vol = shearwarp::Volume::new(dims, [1.0; 3], shearwarp::Samples::U8(cut.into())).unwrap();
    let tf = TransferFunction::new(
        vec![(0.0, 0.0), (100.0, 0.0), (101.0, 0.4)],
        vec![(0.0, [1.0; 3])],
    )
    .unwrap()
    .with_min_opacity(0.1)
    .unwrap();
    // And 2D: the classes kept by block, with their row masks.
    let tf2 = tf
        .clone()
        .with_gradient_opacity(vec![(0.0, 0.0), (3.0, 0.0), (12.0, 1.0)])
        .unwrap();
    for (tf, shading) in [(&tf, true), (&tf2, true), (&tf2, false), (&tf, false)] {
        let r = Renderer::new(
            &vol,
            tf,
            ClassifyOptions {
                nan: NanPolicy::Error,
                shading,
                max_memory: None,
            },
        )
        .unwrap();
        let cv = r.classified();
        let vox = cv.voxels(Mode::Composite);
        let (classes, normals) = (vox.classes(), vox.normals());
        let d = cv.dims();
        for axis in 0..3 {
            let rle = r.encodings().axis(cv, axis);
            let (ci, cj) = ((axis + 1) % 3, (axis + 2) % 3);
            let mut count = 0;
            for k in 0..d[axis] {
                // The slice's box of non-transparent voxels.
                let mut bbox = [usize::MAX, 0, usize::MAX, 0];
                // Span offsets count from the slice's first voxel: its own arrays, or the
                // whole encoding's from its voxel base.
                let (sc, sn) = rle.slice_voxels(k);
                let vb = rle.voxel_base(k);
                for j in 0..d[cj] {
                    let mut dense = vec![None; d[ci]];
                    for sp in rle.row(j, k) {
                        for q in 0..sp.len as usize {
                            let o = sp.offset as usize + q;
                            let n = sn.get(o).copied().unwrap_or(0);
                            assert_eq!(sc[o], rle.classes()[vb + o]);
                            assert_eq!(n, rle.normals().get(vb + o).copied().unwrap_or(0));
                            dense[sp.start as usize + q] = Some((sc[o], n));
                        }
                    }
                    for (i, got) in dense.iter().enumerate() {
                        let mut p = [0; 3];
                        (p[ci], p[cj], p[axis]) = (i, j, k);
                        let idx = p[0] + d[0] * (p[1] + d[1] * p[2]);
                        let c = classes[idx];
                        let want = (cv.class_alpha(c) > 0.0).then_some((c, normals[idx]));
                        assert_eq!(*got, want, "axis {axis} voxel {p:?}");
                        count += want.is_some() as usize;
                        if want.is_some() {
                            bbox = [
                                bbox[0].min(i),
                                bbox[1].max(i + 1),
                                bbox[2].min(j),
                                bbox[3].max(j + 1),
                            ];
                        }
                    }
                }
                // Pixel runs of row pairs (b − 1, b): the pixels a fed by a non-transparent
                // voxel a − 1 or a of either row, in intervals joined across gaps of at most
                // RUN_GAP pixels; every pixel's taps are voxel a of both rows, (class,
                // normal) or zero.
                let voxel = |i: usize, j: usize| -> Option<(u16, u16)> {
                    let mut p = [0; 3];
                    (p[ci], p[cj], p[axis]) = (i, j, k);
                    let idx = p[0] + d[0] * (p[1] + d[1] * p[2]);
                    (cv.class_alpha(classes[idx]) > 0.0).then_some((classes[idx], normals[idx]))
                };
                for b in 0..=d[cj] {
                    let rows: Vec<usize> = [b.wrapping_sub(1), b]
                        .into_iter()
                        .filter(|&j| j < d[cj])
                        .collect();
                    let mut got = vec![None; d[ci] + 1];
                    let mut last_end = 0;
                    let (runs, base) = rle.pair_runs(b, k);
                    assert!(rle.has_pairs(), "axis {axis}: pair runs built");
                    for run in runs {
                        assert!(
                            run.len > 0 && run.start >= last_end,
                            "axis {axis} runs in order"
                        );
                        last_end = run.start + run.len;
                        for q in 0..run.len as usize {
                            let t: [_; 2] = std::array::from_fn(|r| {
                                rle.row_taps()[base[r] + run.taps[r] as usize + q]
                            });
                            got[run.start as usize + q] =
                                Some([t[0][0], t[0][1], t[1][0], t[1][1]]);
                        }
                    }
                    let fed: Vec<bool> = (0..=d[ci])
                        .map(|a| {
                            rows.iter().any(|&j| {
                                (a > 0 && voxel(a - 1, j).is_some())
                                    || (a < d[ci] && voxel(a, j).is_some())
                            })
                        })
                        .collect();
                    // The runs the definition gives: fed intervals, joined across short gaps.
                    let mut want: Vec<(usize, usize)> = Vec::new();
                    for a in (0..fed.len()).filter(|&a| fed[a]) {
                        match want.last_mut() {
                            Some(r) if a <= r.1 + RUN_GAP as usize => r.1 = a + 1,
                            _ => want.push((a, a + 1)),
                        }
                    }
                    let have: Vec<(usize, usize)> = runs
                        .iter()
                        .map(|r| (r.start as usize, (r.start + r.len) as usize))
                        .collect();
                    assert_eq!(have, want, "axis {axis} slice {k} pair {b}: runs");
                    let intervals =
                        fed.windows(2).filter(|w| !w[0] && w[1]).count() + usize::from(fed[0]);
                    joined += intervals - want.len();
                    for (a, g) in got.iter().enumerate() {
                        if let Some(t) = g {
                            for (r, j) in [b.wrapping_sub(1), b].into_iter().enumerate() {
                                let want = if j < d[cj] && a < d[ci] {
                                    voxel(a, j).map_or([0, 0], |(c, n)| [c, n])
                                } else {
                                    [0, 0]
                                };
                                assert_eq!([t[2 * r], t[2 * r + 1]], want, "axis {axis} pixel {a}");
                            }
                        }
                    }
                }
                let b = rle.slice_box(k).map(|x| x as usize);
                if bbox[0] == usize::MAX {
                    assert!(b[0] >= b[1], "axis {axis} slice {k}: empty, box {b:?}");
                } else {
                    assert_eq!(b, bbox, "axis {axis} slice {k}");
                }
            }
            assert_eq!(rle.voxels(), count);
            assert!(count > 0 && count < classes.len());
            // The largest indices stored (what the compositor checks its tables against).
            assert_eq!(Some(rle.max_class()), rle.classes().iter().copied().max());
            assert_eq!(
                rle.max_normal(),
                rle.normals().iter().copied().max().unwrap_or(0)
            );
            assert!(rle.max_class() > 0 && (rle.max_normal() > 0) == shading);
        }
        assert_eq!(r.encodings().built(), vec![0, 1, 2]);
    }
    assert!(joined > 0, "no pair runs were joined across a gap");
}

#[test]
fn opaque_pixel_skipping_matches_the_ray_caster_stopping_per_sample() {
    // Axis-aligned, nearest, step 1: shear-warp with early termination (opaque-pixel links)
    // and the ray caster stopping at the same threshold take the same samples.
    let n = 32;
    let vol = volume_u8([n; 3], |x, y, z| {
        ((x * 13 + y * 7 + z * 29) % 97 + 100) as u8
    });
    let tf = TransferFunction::new(
        vec![(0.0, 0.0), (100.0, 0.05), (197.0, 0.4)],
        vec![(0.0, [1.0; 3])],
    )
    .unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let view = View::builder().size(n, n).build().unwrap();
    for max_opacity in [0.3f32, 0.7, 0.95] {
        let s = RenderSettings {
            interp: Interp::Nearest,
            max_opacity,
            background: [0.0; 4],
            ..Default::default()
        };
        let a = r.render(&view, &s).unwrap();
        let rc = RayCastSettings {
            interp: Interp::Nearest,
            step: 1.0,
            early_termination: true,
            precision: Precision::F32,
            preintegrated: false,
        };
        let b = r.raycast(&view, &s, &rc).unwrap();
        for (p, q) in a.data.iter().zip(&b.data) {
            for c in 0..4 {
                assert!(
                    (p[c] - q[c]).abs() < 1e-5,
                    "max opacity {max_opacity}: {p:?} vs {q:?}"
                );
            }
        }
        // Stopping early really stopped: the opacity is below what the full ray reaches.
        let full = r
            .render(
                &view,
                &RenderSettings {
                    max_opacity: 1.0,
                    ..s.clone()
                },
            )
            .unwrap();
        assert!(a
            .data
            .iter()
            .zip(&full.data)
            .any(|(p, q)| p[3] < q[3] - 1e-3));
    }
}

#[test]
fn an_identity_warp_is_a_copy() {
    let n = 40;
    let vol = volume_u8([n, n, 12], |x, y, z| ((x + 2 * y + 3 * z) % 200) as u8);
    let tf = TransferFunction::new(vec![(0.0, 0.0), (200.0, 0.3)], vec![(0.0, [0.2, 0.6, 1.0])])
        .unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let view = View::builder().size(n, n).build().unwrap();
    let s = RenderSettings {
        background: [0.0; 4],
        ..Default::default()
    };
    let f = r.factorize(&view).unwrap();
    assert!(f.warp_is_identity());
    let inter = r.intermediate(&f, &s).unwrap();
    let img = r.render(&view, &s).unwrap();
    assert_eq!((inter.width, inter.height), (n + 1, n + 1));
    for y in 0..n {
        for x in 0..n {
            assert_eq!(img.get(x, y), inter.get(x, y));
        }
    }
}

#[test]
fn reclassifying_for_a_new_transfer_function_equals_classifying_from_scratch() {
    let vol = shearwarp::demo_volume().unwrap();
    let sc = Scene::demo();
    let opts = sc.classify_options().unwrap();
    let s = sc.settings().unwrap();
    let view = sc.view().unwrap();
    let first = sc.transfer_function(vol.sample_type(), 0.0, 255.0).unwrap();
    let second = TransferFunction::new(
        vec![(0.0, 0.0), (60.0, 0.0), (90.0, 0.8)],
        vec![(0.0, [1.0, 0.8, 0.6]), (255.0, [1.0; 3])],
    )
    .unwrap()
    .with_gradient_opacity(vec![(0.0, 0.2), (30.0, 1.0)])
    .unwrap()
    .with_min_opacity(0.02)
    .unwrap();
    let third = TransferFunction::new(
        vec![(0.0, 0.0), (150.0, 0.0), (151.0, 0.5)],
        vec![(0.0, [1.0; 3])],
    )
    .unwrap();
    let mut r = Renderer::new(&vol, &first, opts).unwrap();
    r.render(&view, &s).unwrap(); // builds an RLE that reclassification must drop
    for tf in [&second, &third, &first] {
        r.set_transfer_function(tf).unwrap();
        let fresh = Renderer::new(&vol, tf, opts).unwrap();
        assert_eq!(
            r.render(&view, &s).unwrap(),
            fresh.render(&view, &s).unwrap()
        );
        assert_eq!(
            r.classified().used_classes(),
            fresh.classified().used_classes()
        );
    }
}

#[test]
fn every_intermediate_pixel_outside_the_content_box_is_zero() {
    // The warp skips what lies outside `bounds`; nothing may be there.
    let (_, _, r, base) = demo();
    for (rot, ss, zs) in [
        (0.0, 1, 1),
        (37.0, 1, 1),
        (130.0, 2, 1),
        (200.0, 1, 2),
        (290.0, 3, 3),
    ] {
        let view = View::builder()
            .rotate(Axis::Y, rot)
            .rotate(Axis::X, -15.0)
            .size(128, 128)
            .build()
            .unwrap();
        let f = r.factorize(&view).unwrap();
        let s = RenderSettings {
            supersample: ss,
            slice_samples: zs,
            max_opacity: 1.0,
            ..base.clone()
        };
        let img = r.intermediate(&f, &s).unwrap();
        let [u0, u1, v0, v1] = img.bounds;
        assert!(u0 < u1 && v0 < v1 && u1 <= img.width && v1 <= img.height);
        let mut inside = 0;
        for v in 0..img.height {
            for u in 0..img.width {
                let p = img.get(u, v);
                if (u0..u1).contains(&u) && (v0..v1).contains(&v) {
                    inside += (p[3] > 0.0) as usize;
                } else {
                    assert_eq!(
                        p, [0.0; 4],
                        "y:{rot} s {ss} m {zs}: pixel ({u}, {v}) outside {:?}",
                        img.bounds
                    );
                }
            }
        }
        assert!(inside > 1000, "y:{rot}: {inside} non-empty pixels");
    }
}

#[test]
fn the_classified_volume_keeps_the_volume_it_was_made_from_and_little_else() {
    // The demo (2D classification, shaded): classes and normals only in occupied blocks, no
    // scalar class array until a mode needs one.
    let (mut vol, sc, r, base) = demo();
    let n = vol.len();
    // (Dense, the 2D classes, normals and scalar classes would be 6 bytes a voxel.)
    assert!(
        r.memory_bytes() < 2 * n,
        "{} bytes for {n} voxels",
        r.memory_bytes()
    );
    let view = sc.views().unwrap().remove(0);
    let mip = RenderSettings {
        mode: Mode::Mip,
        lighting: None,
        ..base.clone()
    };
    let (composite, intensity) = (
        r.render(&view, &base).unwrap(),
        Renderer::new(
            &vol,
            &r.classified().transfer_function().clone(),
            NanPolicy::Error,
        )
        .unwrap()
        .render(&view, &mip)
        .unwrap(),
    );
    // The volume changed after classification: the renderer keeps the samples it was made
    // from (shared until then, copied on write), for its lazily made scalar classes and for
    // reclassification.
    match vol.samples_mut() {
        shearwarp::Samples::U8(s) => s.iter_mut().for_each(|v| *v = 255 - *v),
        _ => unreachable!("brainsmall is u8"),
    }
    assert_eq!(r.render(&view, &mip).unwrap(), intensity);
    assert!(r.memory_bytes() >= 2 * n); // now with the scalar classes
    let mut r = r;
    let tf = r.classified().transfer_function().clone();
    r.set_transfer_function(&tf).unwrap();
    assert_eq!(r.render(&view, &base).unwrap(), composite);
}
