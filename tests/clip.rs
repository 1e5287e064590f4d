//! Crop box and clip planes: a cut renders as the volume with the cut voxels emptied (the
//! same pixels, bitwise), a centred crop as the cropped volume, the ray caster agrees, a
//! cut adds no opacity of its own, and moving it reuses the classification.

mod common;
use common::volume_u8;
use shearwarp::{
    Axis, Clip, ClipPlane, Crop, DepthCue, Interp, Mode, NanPolicy, RayCastSettings,
    RenderSettings, Renderer, Samples, TransferFunction, View, Volume,
};

/// A lumpy ball with holes: many spans per scanline, values 60..250 inside, 0 outside, and
/// 255 at the centre (so that a crop around it keeps the value range, which the intensity
/// modes' grey scale and the classes follow).
fn lumpy() -> Volume {
    let mut v = volume_u8([23, 19, 17], |x, y, z| {
        let d = [x as f64 - 11.0, y as f64 - 9.0, z as f64 - 8.0];
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if r == 0.0 {
            255
        } else if r < 8.5 && (x * 3 + y * 5 + z * 7) % 11 > 2 {
            (60 + (x * 7 + y * 13 + z * 5) % 190) as u8
        } else {
            0
        }
    });
    v.set_spacing([1.0, 1.2, 0.8]).unwrap();
    v
}

fn colour_tf() -> TransferFunction {
    TransferFunction::new(
        vec![(0.0, 0.0), (20.0, 0.0), (250.0, 0.6)],
        vec![(0.0, [0.9, 0.3, 0.2]), (255.0, [0.2, 0.6, 0.9])],
    )
    .unwrap()
}

fn grey_tf() -> TransferFunction {
    TransferFunction::new(
        vec![(0.0, 0.0), (20.0, 0.0), (250.0, 0.6)],
        vec![(0.0, [0.2; 3]), (255.0, [1.0; 3])],
    )
    .unwrap()
}

/// `vol` with every voxel the cut does not keep set to 0 (transparent under both transfer
/// functions).
fn emptied(vol: &Volume, clip: &Clip) -> Volume {
    let vc = clip.voxels(vol.dims(), vol.spacing()).unwrap().unwrap();
    let [nx, ny, _] = vol.dims();
    let Samples::U8(d) = vol.samples() else {
        unreachable!()
    };
    let d = d
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let p = [
                (i % nx) as i64,
                ((i / nx) % ny) as i64,
                (i / (nx * ny)) as i64,
            ];
            if vc.keeps(p) {
                v
            } else {
                0
            }
        })
        .collect();
    Volume::new(vol.dims(), vol.spacing(), Samples::U8(d)).unwrap()
}

fn views() -> Vec<View> {
    let b = || View::builder().size(71, 63).zoom(0.8);
    vec![
        // Principal axes z, x (both slice orders) and y.
        b().rotate(Axis::Y, 20.0)
            .rotate(Axis::X, 15.0)
            .build()
            .unwrap(),
        b().rotate(Axis::Y, 70.0)
            .rotate(Axis::X, -10.0)
            .build()
            .unwrap(),
        b().rotate(Axis::Y, 250.0).build().unwrap(),
        b().rotate(Axis::X, 75.0)
            .rotate(Axis::Y, 5.0)
            .build()
            .unwrap(),
    ]
}

fn cuts() -> Vec<Clip> {
    vec![
        Clip {
            crop: Some(Crop::parse("3:19,:14,4.8mm:").unwrap()),
            planes: vec![],
        },
        Clip {
            crop: None,
            planes: vec![ClipPlane::parse("1,0.5,-0.3,1").unwrap()],
        },
        Clip {
            crop: Some(Crop::parse(":,2:,:").unwrap()),
            planes: vec![
                ClipPlane::parse("0,0,1,-2").unwrap(),
                ClipPlane::parse("-0.2,1,0.4,-3").unwrap(),
            ],
        },
    ]
}

#[test]
fn a_cut_renders_the_volume_with_the_cut_voxels_emptied_bitwise() {
    let vol = lumpy();
    let variants: Vec<RenderSettings> = vec![
        RenderSettings::default(),
        RenderSettings {
            max_opacity: 0.9,
            ..Default::default()
        },
        RenderSettings {
            interp: Interp::Nearest,
            ..Default::default()
        },
        RenderSettings {
            slice_samples: 2,
            ..Default::default()
        },
        RenderSettings {
            supersample: 2,
            max_opacity: 0.95,
            ..Default::default()
        },
        RenderSettings {
            depth_cue: Some(DepthCue {
                front: 1.0,
                density: 0.8,
            }),
            ..Default::default()
        },
    ];
    let mut compared = 0usize;
    for tf in [colour_tf(), grey_tf()] {
        let whole = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
        for clip in cuts() {
            let cut = Renderer::new(&emptied(&vol, &clip), &tf, NanPolicy::Error).unwrap();
            for s in &variants {
                let with = RenderSettings {
                    clip: clip.clone(),
                    ..s.clone()
                };
                for v in views() {
                    let a = whole.render(&v, &with).unwrap();
                    let b = cut.render(&v, s).unwrap();
                    assert!(
                        a.data == b.data,
                        "{clip:?} {s:?}: the cut differs from the emptied volume"
                    );
                    let full = whole.render(&v, s).unwrap();
                    assert!(a.data != full.data, "{clip:?}: the cut changed nothing");
                    compared += a.data.iter().filter(|p| p[0] > 0.0).count();
                }
            }
        }
    }
    assert!(compared > 50_000, "{compared}");
}

/// The voxels `lo..hi` per axis of `vol`, as a volume of their own.
fn cropped(vol: &Volume, lo: [usize; 3], hi: [usize; 3]) -> Volume {
    let [nx, ny, _] = vol.dims();
    let Samples::U8(d) = vol.samples() else {
        unreachable!()
    };
    let mut out = Vec::new();
    for z in lo[2]..hi[2] {
        for y in lo[1]..hi[1] {
            for x in lo[0]..hi[0] {
                out.push(d[x + nx * (y + ny * z)]);
            }
        }
    }
    let dims = [0, 1, 2].map(|c| hi[c] - lo[c]);
    Volume::new(dims, vol.spacing(), Samples::U8(out.into())).unwrap()
}

#[test]
fn a_centred_crop_renders_like_the_cropped_volume() {
    // Centred, so that the cropped volume sits where the crop does; the zoom keeps the
    // scale (a view's zoom is relative to the volume's largest extent). The ray caster,
    // whose samples are fixed in the view, gives the same image for both on every view;
    // shear-warp does on axis-aligned views, while on oblique ones the two are sheared with
    // different fractional offsets per slice (the cropped volume's slices start elsewhere),
    // so they differ by shear-warp's resampling error, which the first test pins down.
    let vol = lumpy();
    let small = cropped(&vol, [3, 2, 4], [20, 17, 13]);
    let ext = |v: &Volume| {
        (0..3)
            .map(|c| v.dims()[c] as f64 * v.spacing()[c])
            .fold(0.0, f64::max)
    };
    let clip = Clip {
        crop: Some(Crop::parse("3:20,2:17,4:13").unwrap()),
        planes: vec![],
    };
    let worst = |a: &shearwarp::Image, c: &shearwarp::Image| {
        a.data
            .iter()
            .zip(&c.data)
            .flat_map(|(p, q)| (0..4).map(move |i| (p[i] - q[i]).abs()))
            .fold(0.0f32, f32::max)
    };
    let b = || View::builder().size(71, 63).zoom(0.8);
    let aligned = [
        b().build().unwrap(),
        b().rotate(Axis::Y, 90.0).build().unwrap(),
        b().rotate(Axis::X, -90.0).build().unwrap(),
    ];
    let rc = RayCastSettings {
        step: 0.5,
        ..RayCastSettings::reference()
    };
    let mut checked = 0;
    for (tf, mode) in [
        (colour_tf(), Mode::Composite),
        (grey_tf(), Mode::Composite),
        (grey_tf(), Mode::Mip),
        (grey_tf(), Mode::Average),
    ] {
        let whole = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
        let part = Renderer::new(&small, &tf, NanPolicy::Error).unwrap();
        let s = RenderSettings {
            mode,
            ..Default::default()
        };
        let cut = RenderSettings {
            clip: clip.clone(),
            ..s.clone()
        };
        let scaled = |v: &View| {
            View::builder()
                .rotation(v.rotation())
                .size(v.width(), v.height())
                .zoom(v.zoom() * ext(&small) / ext(&vol))
                .build()
                .unwrap()
        };
        for (i, v) in aligned.iter().chain(&views()).enumerate() {
            let a = whole.raycast(v, &cut, &rc).unwrap();
            let c = part.raycast(&scaled(v), &s, &rc).unwrap();
            assert!(
                worst(&a, &c) < 1e-4,
                "{mode:?} view {i}: ray caster off by {}",
                worst(&a, &c)
            );
            if i < aligned.len() {
                let a = whole.render(v, &cut).unwrap();
                let c = part.render(&scaled(v), &s).unwrap();
                assert!(
                    worst(&a, &c) < 1e-4,
                    "{mode:?} view {i}: off by {}",
                    worst(&a, &c)
                );
                assert!(a.data.iter().filter(|p| p[0] > 0.05).count() > 500);
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 12);
}

#[test]
fn the_ray_caster_cuts_the_same_voxels() {
    // Its reference for a cut: the ray caster of the emptied volume, bitwise; and the
    // shear-warp render of the cut as close to it as the uncut render is to its own.
    let vol = lumpy();
    let tf = colour_tf();
    let whole = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let rc = RayCastSettings {
        step: 0.5,
        ..RayCastSettings::reference()
    };
    let rmse = |a: &shearwarp::Image, b: &shearwarp::Image| {
        let s: f64 = a
            .data
            .iter()
            .zip(&b.data)
            .flat_map(|(p, q)| (0..3).map(move |i| ((p[i] - q[i]) as f64).powi(2)))
            .sum();
        (s / (a.data.len() * 3) as f64).sqrt()
    };
    for clip in cuts() {
        let cut = Renderer::new(&emptied(&vol, &clip), &tf, NanPolicy::Error).unwrap();
        let s = RenderSettings {
            clip: clip.clone(),
            ..Default::default()
        };
        for v in views() {
            let a = whole.raycast(&v, &s, &rc).unwrap();
            let b = cut.raycast(&v, &RenderSettings::default(), &rc).unwrap();
            assert!(a.data == b.data, "{clip:?}: ray caster");
            let uncut = rmse(
                &whole.render(&v, &RenderSettings::default()).unwrap(),
                &whole.raycast(&v, &RenderSettings::default(), &rc).unwrap(),
            );
            let e = rmse(&whole.render(&v, &s).unwrap(), &a);
            assert!(e < 2.0 * uncut + 0.01, "{clip:?}: {e} against {uncut}");
        }
    }
}

#[test]
fn a_clip_plane_through_a_solid_adds_no_opacity_at_the_cut() {
    // A solid ball of one value, visible only where its gradient is (gradient opacity): a
    // shell. Seen along z, a ray through the whole ball crosses the shell twice, each time
    // with the same opacity a (the ball and the slices are symmetric about the centre), so
    // 1 − A = (1 − a)². Clipping the front half away must leave exactly one crossing,
    // a = 1 − √(1 − A): nothing at the cut itself. Emptying the voxels instead (what
    // clipping the data before classification does) makes the cut face a gradient and
    // paints an opaque disc there.
    let n = 40;
    let vol = volume_u8([n, n, n], |x, y, z| {
        let d = [x, y, z].map(|c| c as f64 - 19.5);
        if (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() < 16.0 {
            200
        } else {
            0
        }
    });
    let tf = TransferFunction::new(vec![(0.0, 0.0), (200.0, 0.3)], vec![(0.0, [1.0; 3])])
        .unwrap()
        .with_gradient_opacity(vec![(0.0, 0.0), (30.0, 1.0)])
        .unwrap();
    let clip = Clip {
        crop: None,
        // Keeps z ≥ 0 mm from the centre, voxels 20..40: the view looks along +z, so the
        // front half is cut away.
        planes: vec![ClipPlane::parse("0,0,1,0").unwrap()],
    };
    let view = View::builder().size(64, 64).build().unwrap();
    let plain = RenderSettings {
        background: [0.0; 4],
        ..Default::default()
    };
    let s = RenderSettings {
        clip: clip.clone(),
        ..plain.clone()
    };
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let full = r.render(&view, &plain).unwrap();
    let a = r.render(&view, &s).unwrap();
    let e = Renderer::new(&emptied(&vol, &clip), &tf, NanPolicy::Error).unwrap();
    let b = e.render(&view, &plain).unwrap();
    // The disc of the cut, well inside the shell.
    let mut checked = 0;
    for y in 22..42 {
        for x in 22..42 {
            let (whole, cut, emptied) = (full.get(x, y)[3], a.get(x, y)[3], b.get(x, y)[3]);
            let once = 1.0 - (1.0 - whole).sqrt();
            assert!(
                (cut - once).abs() < 1e-4,
                "({x},{y}): {cut}, one crossing {once}"
            );
            assert!(emptied > cut + 0.1, "({x},{y}): {emptied} vs {cut}");
            checked += 1;
        }
    }
    assert_eq!(checked, 400);
}

#[test]
fn moving_a_cut_reuses_the_classification_and_the_encoding() {
    let vol = lumpy();
    let tf = colour_tf();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let v = &views()[0];
    r.render(v, &RenderSettings::default()).unwrap();
    let bytes = r.memory_bytes();
    for d in [-4.0, -1.5, 0.0, 2.5] {
        let s = RenderSettings {
            clip: Clip {
                crop: None,
                planes: vec![ClipPlane {
                    normal: [0.3, 1.0, 0.0],
                    offset: d,
                }],
            },
            ..Default::default()
        };
        let a = r.render(v, &s).unwrap();
        let fresh = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
        assert!(a.data == fresh.render(v, &s).unwrap().data, "offset {d}");
        assert_eq!(
            r.memory_bytes(),
            bytes,
            "nothing built again for offset {d}"
        );
    }
}
