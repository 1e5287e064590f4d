//! Pre-integrated classification in the ray caster: what it must equal (the classic ray
//! caster, where the transfer function is constant) and what it must do better (a stiff
//! transfer function, against the fine pre-integrated reference).

mod common;
use common::volume_u8;
use shearwarp::metrics::compare;
use shearwarp::{
    Axis, ClassifyOptions, Clip, Crop, DepthCue, Interp, Light, Lighting, Material, NanPolicy,
    Phantom, Precision, RayCastSettings, RenderSettings, Renderer, SampleType, TransferFunction,
    View,
};

fn lighting() -> Lighting {
    Lighting {
        lights: vec![Light {
            direction: [0.3, 0.2, 1.0],
            color: [1.0, 0.9, 0.8],
        }],
        material: Material::default(),
        two_sided: false,
    }
}

fn rc(step: f64, preintegrated: bool) -> RayCastSettings {
    RayCastSettings {
        interp: Interp::Bilinear,
        step,
        early_termination: false,
        precision: Precision::F64,
        preintegrated,
    }
}

/// Marschner-Lobb `n`³ under a step of the opacity at half its range (0 up to 127, 0.6 from
/// 128): the stiff scene.
fn stiff(n: usize) -> Renderer {
    let vol = Phantom::MarschnerLobb.volume(n, SampleType::U8).unwrap();
    let tf = TransferFunction::new(
        vec![(0.0, 0.0), (127.0, 0.0), (128.0, 0.6), (255.0, 0.6)],
        vec![(0.0, [1.0; 3])],
    )
    .unwrap();
    Renderer::new(&vol, &tf, NanPolicy::Error).unwrap()
}

/// Lit by `lighting()`, on a transparent background.
fn lit() -> RenderSettings {
    RenderSettings {
        lighting: Some(lighting()),
        background: [0.0; 4],
        ..Default::default()
    }
}

fn views(n: usize) -> Vec<View> {
    vec![
        View::builder().size(n, n).build().unwrap(),
        View::builder()
            .rotate(Axis::X, 28.0)
            .rotate(Axis::Y, -61.0)
            .size(n, n)
            .build()
            .unwrap(),
    ]
}

#[test]
fn a_constant_transfer_function_composites_as_the_classic_ray_caster() {
    // Whatever the values, every voxel has the same opacity and colour: the segments between
    // samples are those of the classic samples, shading, depth cue, faces and cuts included.
    let vol = volume_u8([14, 11, 9], |x, y, z| {
        ((x * 37 + y * 11 + z * 71) % 256) as u8
    });
    let tf = TransferFunction::new(
        vec![(0.0, 0.23), (255.0, 0.23)],
        vec![(0.0, [0.3, 0.7, 0.5])],
    )
    .unwrap();
    let r = Renderer::new(
        &vol,
        &tf,
        ClassifyOptions {
            nan: NanPolicy::Error,
            shading: true,
            max_memory: None,
        },
    )
    .unwrap();
    let crop = Clip {
        crop: Some(Crop::parse("2:12,:,1:8").unwrap()),
        planes: Vec::new(),
    };
    for (lit, cue, clip) in [
        (false, None, Clip::default()),
        (
            true,
            Some(DepthCue {
                front: 1.3,
                density: 0.9,
            }),
            Clip::default(),
        ),
        (true, None, crop),
    ] {
        let s = RenderSettings {
            lighting: lit.then(lighting),
            depth_cue: cue,
            clip,
            background: [0.0; 4],
            ..Default::default()
        };
        for view in views(24) {
            for step in [1.0, 0.4] {
                let a = r.raycast(&view, &s, &rc(step, false)).unwrap();
                let b = r.raycast(&view, &s, &rc(step, true)).unwrap();
                let e = worst(&a, &b);
                assert!(e < 1e-5, "lit {lit} step {step}: {e}");
                assert!(a.data.iter().any(|p| p[3] > 0.5), "the volume shows");
            }
        }
    }
}

#[test]
fn a_step_transfer_function_converges_where_the_classic_one_stalls() {
    // Marschner-Lobb with opacity stepping at half its range: the classic ray caster
    // interpolates opacities of 0 and 0.6 across the step and keeps its error as the step
    // shrinks; pre-integration samples the step where the interpolated value crosses it.
    let r = stiff(32);
    let s = lit();
    let view = &views(48)[1];
    let reference = r
        .raycast(view, &s, &RayCastSettings::preintegrated_reference())
        .unwrap();
    let err = |step: f64, pre: bool| {
        compare(&r.raycast(view, &s, &rc(step, pre)).unwrap(), &reference)
            .unwrap()
            .rmse
    };
    let (classic_half, pre_half) = (err(0.5, false), err(0.5, true));
    let (classic_quarter, pre_quarter) = (err(0.25, false), err(0.25, true));
    assert!(
        pre_half < 0.5 * classic_half,
        "step 0.5: pre-integrated {pre_half}, classic {classic_half}"
    );
    // Halving the step: pre-integration's error falls by more than half, the classic one's
    // by less than a quarter (its floor is the model, not the sampling).
    assert!(pre_quarter < 0.5 * pre_half, "{pre_quarter} {pre_half}");
    assert!(
        classic_quarter > 0.75 * classic_half,
        "{classic_quarter} {classic_half}"
    );
}

#[test]
fn a_gradient_ramp_scales_the_segments_as_the_classic_classes() {
    // A constant transfer function with a gradient-opacity ramp, at step 1 (where the opacity
    // correction is the identity, so that interpolating the voxels' opacities and
    // interpolating their ramp factors agree): the classic classes quantise the opacity to 8
    // bits, so the two agree to that.
    let vol = Phantom::Sphere.volume(20, SampleType::U8).unwrap();
    let tf = TransferFunction::new(vec![(0.0, 0.5), (255.0, 0.5)], vec![(0.0, [1.0; 3])])
        .unwrap()
        .with_gradient_opacity(vec![(0.0, 0.0), (20.0, 1.0)])
        .unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let s = RenderSettings {
        background: [0.0; 4],
        ..Default::default()
    };
    for view in views(32) {
        let a = r.raycast(&view, &s, &rc(1.0, false)).unwrap();
        let b = r.raycast(&view, &s, &rc(1.0, true)).unwrap();
        let e = compare(&a, &b).unwrap();
        assert!(e.max_abs < 4e-3, "{e:?}");
        assert!(a.data.iter().any(|p| p[3] > 0.3), "the shell shows");
    }
}

fn worst(a: &shearwarp::Image, b: &shearwarp::Image) -> f32 {
    a.data
        .iter()
        .zip(&b.data)
        .map(|(p, q)| (0..4).map(|c| (p[c] - q[c]).abs()).fold(0.0, f32::max))
        .fold(0.0, f32::max)
}

#[test]
fn shear_warp_pre_integrated_with_a_constant_transfer_function_is_classic_shear_warp() {
    // The segment of a constant transfer function is the classic sample's whatever the two
    // values, so pre-integrated shear-warp composites the classic images: shaded, depth-cued,
    // cropped and clipped, with early termination, on views along each axis, at 45° and
    // oblique.
    let vol = volume_u8([14, 11, 9], |x, y, z| {
        ((x * 37 + y * 11 + z * 71) % 256) as u8
    });
    let tf = TransferFunction::new(
        vec![(0.0, 0.23), (255.0, 0.23)],
        vec![(0.0, [0.3, 0.7, 0.5])],
    )
    .unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let cut = Clip {
        crop: Some(Crop::parse("2:12,:,1:8").unwrap()),
        planes: vec![shearwarp::ClipPlane::parse("1,1,0,-2").unwrap()],
    };
    let mut views = views(24);
    for (axis, deg) in [
        (Axis::Y, 90.0),
        (Axis::X, 90.0),
        (Axis::Y, 45.0),
        (Axis::Y, 200.0),
    ] {
        views.push(
            View::builder()
                .rotate(axis, deg)
                .size(24, 24)
                .build()
                .unwrap(),
        );
    }
    for (lit, cue, clip, early) in [
        (false, None, Clip::default(), 1.0),
        (
            true,
            Some(DepthCue {
                front: 1.3,
                density: 0.9,
            }),
            Clip::default(),
            1.0,
        ),
        (true, None, cut, 0.9),
    ] {
        for view in &views {
            let s = RenderSettings {
                lighting: lit.then(lighting),
                depth_cue: cue,
                clip: clip.clone(),
                max_opacity: early,
                background: [0.0; 4],
                ..Default::default()
            };
            for ss in [1, 2] {
                let s = RenderSettings {
                    supersample: ss,
                    ..s.clone()
                };
                let classic = r.render(view, &s).unwrap();
                let pre = r
                    .render(
                        view,
                        &RenderSettings {
                            preintegrated: true,
                            ..s.clone()
                        },
                    )
                    .unwrap();
                let e = worst(&classic, &pre);
                // Early termination stops both at the first sample past the threshold, so
                // they agree exactly there too.
                assert!(e < 2e-5, "lit {lit} cue {cue:?} early {early} ss {ss}: {e}");
                assert!(classic.data.iter().any(|p| p[3] > 0.3), "the volume shows");
            }
        }
    }
}

#[test]
fn shear_warp_pre_integrated_approaches_the_pre_integrated_ray_caster() {
    // The stiff scene, at one pixel per voxel (where the warp adds no blur of its own): on
    // views off the axes, where the slices' samples fall between voxels and the classic
    // samples blend opacities of 0 and 0.6 across the step, pre-integrated shear-warp's error
    // against the pre-integrated reference is well under classic shear-warp's. (On an
    // axis-aligned view every sample is a voxel's own value, and the two models differ only
    // by the segments across the step.)
    let r = stiff(64);
    let s = lit();
    let pre = RenderSettings {
        preintegrated: true,
        ..s.clone()
    };
    for view in [
        View::builder()
            .rotate(Axis::Y, 45.0)
            .size(64, 64)
            .build()
            .unwrap(),
        views(64).remove(1),
    ] {
        let reference = r
            .raycast(&view, &s, &RayCastSettings::preintegrated_reference())
            .unwrap();
        let classic = compare(&r.render(&view, &s).unwrap(), &reference)
            .unwrap()
            .rmse;
        let pre = compare(&r.render(&view, &pre).unwrap(), &reference)
            .unwrap()
            .rmse;
        assert!(
            pre < 0.8 * classic,
            "pre-integrated {pre}, classic {classic}"
        );
    }
}

#[test]
fn pre_integration_refuses_what_it_does_not_do() {
    let vol = volume_u8([8, 8, 8], |x, _, _| x as u8 * 30);
    let r = Renderer::new(
        &vol,
        &TransferFunction::preset(shearwarp::Preset::Grey, 0.0, 255.0),
        NanPolicy::Error,
    )
    .unwrap();
    let view = View::builder().size(16, 16).build().unwrap();
    for (s, why) in [
        (
            RenderSettings {
                interp: Interp::Nearest,
                ..Default::default()
            },
            "bilinear",
        ),
        (
            RenderSettings {
                mode: shearwarp::Mode::Mip,
                ..Default::default()
            },
            "composite mode",
        ),
    ] {
        let s = RenderSettings {
            preintegrated: true,
            ..s
        };
        let e = r.render(&view, &s).unwrap_err().to_string();
        assert!(e.contains(why), "{e}");
    }
}

#[test]
fn shear_warp_pre_integrated_axis_aligned_is_the_pre_integrated_ray_caster_at_step_one() {
    // Image = volume size on an axis-aligned view: pixel (i, j) is voxel column (i, j), and
    // both take the segments between consecutive voxel centres, the first slice's from its
    // own value. Dense to its faces, so that the first and last slices count.
    let n = 20;
    let vol = volume_u8([n, n, n], |x, y, z| {
        ((x * 37 + y * 11 + z * 71) % 256) as u8
    });
    let tf = TransferFunction::new(
        vec![
            (0.0, 0.0),
            (100.0, 0.0),
            (101.0, 0.5),
            (200.0, 0.1),
            (255.0, 0.9),
        ],
        vec![(0.0, [0.2, 0.4, 1.0]), (255.0, [1.0, 0.9, 0.3])],
    )
    .unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    for (lit, sample_normals) in [(false, false), (true, false), (true, true)] {
        let s = RenderSettings {
            lighting: lit.then(lighting),
            preintegrated: true,
            sample_normals,
            background: [0.0; 4],
            ..Default::default()
        };
        let view = View::builder().size(n, n).build().unwrap();
        let sw = r.render(&view, &s).unwrap();
        let rc = r.raycast(&view, &s, &rc(1.0, true)).unwrap();
        let e = worst(&sw, &rc);
        assert!(e < 1e-4, "lit {lit} sample normals {sample_normals}: {e}");
        assert!(sw.data.iter().any(|p| p[3] > 0.3));
    }
}

#[test]
fn shear_warp_pre_integrated_planes_are_the_ray_caster_at_the_planes_step() {
    // Axis-aligned at one pixel per voxel, m segments per slice spacing sample the ray where
    // the pre-integrated ray caster at step 1/m does: the segments between slices, and those
    // where a ray enters and leaves the voxels (a volume dense to its faces, and one with
    // empty gaps inside).
    let n = 16;
    for gaps in [false, true] {
        let vol = volume_u8([n, n, n], |x, y, z| {
            if gaps && (z == 5 || (z == 9 && x > 4)) {
                0
            } else {
                ((x * 37 + y * 11 + z * 71) % 256) as u8
            }
        });
        let tf = TransferFunction::new(
            vec![(0.0, 0.0), (100.0, 0.0), (101.0, 0.5), (255.0, 0.3)],
            vec![(0.0, [0.2, 0.4, 1.0]), (255.0, [1.0, 0.9, 0.3])],
        )
        .unwrap();
        let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
        for (lit, m, sample_normals) in [
            (false, 2, false),
            (true, 2, false),
            (true, 3, false),
            (true, 3, true),
        ] {
            let s = RenderSettings {
                lighting: lit.then(lighting),
                preintegrated: true,
                sample_normals,
                slice_samples: m,
                background: [0.0; 4],
                ..Default::default()
            };
            let view = View::builder().size(n, n).build().unwrap();
            let sw = r.render(&view, &s).unwrap();
            let rays = r.raycast(&view, &s, &rc(1.0 / m as f64, true)).unwrap();
            let e = worst(&sw, &rays);
            assert!(e < 1e-4, "gaps {gaps} lit {lit} m {m}: {e}");
            let one = r
                .render(
                    &view,
                    &RenderSettings {
                        slice_samples: 1,
                        ..s.clone()
                    },
                )
                .unwrap();
            assert!(worst(&sw, &one) > 1e-3, "the planes change the image");
        }
    }
}

#[test]
fn shear_warp_pre_integrated_planes_stay_finite_where_a_sample_has_almost_no_weight() {
    // At 45° the shear moves a slice by a whole voxel, give or take a rounding: a pixel at a
    // slice's edge then has one voxel of almost zero bilinear weight, and a plane's weight
    // lerped from the slice in front's to that one can round to zero at the back slice
    // (before the guard, thousands of NaN pixels in each of these images).
    let tf = TransferFunction::new(
        vec![(0.0, 0.0), (60.0, 0.0), (61.0, 0.2), (255.0, 0.4)],
        vec![(0.0, [0.2, 0.4, 1.0]), (255.0, [1.0, 0.9, 0.3])],
    )
    .unwrap();
    let vol = volume_u8([21, 17, 13], |x, y, z| {
        (90 + (x * 7 + y * 3 + z * 5) % 120) as u8
    });
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    for (axis, deg) in [(Axis::Y, 45.0), (Axis::X, -45.0)] {
        let view = View::builder()
            .rotate(axis, deg)
            .size(96, 96)
            .build()
            .unwrap();
        for m in [2, 3] {
            let s = RenderSettings {
                lighting: Some(lighting()),
                preintegrated: true,
                slice_samples: m,
                background: [0.0; 4],
                ..Default::default()
            };
            let img = r.render(&view, &s).unwrap();
            let bad = img.data.iter().filter(|p| !p.iter().all(|c| c.is_finite()));
            assert_eq!(bad.count(), 0, "{axis:?} {deg}° with {m} planes");
            assert!(img.data.iter().any(|p| p[3] > 0.5), "the volume shows");
        }
    }
}

#[test]
fn shear_warp_pre_integrated_planes_converge_at_45_degrees() {
    // At 45° the ray crosses a whole voxel between two slices: planes that sample it where it
    // crosses them converge to the pre-integrated reference as they are added (8 planes: 0.42
    // of 2 planes' error, measured); blending the two slices' own samples instead stalls
    // (0.89).
    let r = stiff(32);
    let view = View::builder()
        .rotate(Axis::Y, 45.0)
        .size(64, 64)
        .build()
        .unwrap();
    let s = lit();
    let reference = r
        .raycast(&view, &s, &RayCastSettings::preintegrated_reference())
        .unwrap();
    let error = |planes: usize| {
        let pre = RenderSettings {
            preintegrated: true,
            supersample: 2,
            slice_samples: planes,
            ..s.clone()
        };
        compare(&r.render(&view, &pre).unwrap(), &reference)
            .unwrap()
            .rmse
    };
    let (two, eight) = (error(2), error(8));
    assert!(eight < 0.5 * two, "2 planes {two}, 8 planes {eight}");
}
