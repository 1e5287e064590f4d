//! One-pass shadows: against the ray caster's shadow rays, where the shadow must fall, what
//! must not change (a light nothing blocks, a light along the view, cut-away occluders), and
//! the refusals.

mod common;
use common::volume_u8;
use shearwarp::metrics::compare;
use shearwarp::{
    Axis, Clip, Crop, DepthCue, Image, Interp, Light, Lighting, Material, NanPolicy,
    RayCastSettings, RenderSettings, Renderer, Shadows, TransferFunction, View,
};

/// 48³: an opaque ball (radius 7 at x 20, y 24, z 12) in front of an opaque wall
/// (z 34 ..= 40), empty elsewhere; without `ball`, the wall alone.
fn scene(ball: bool) -> Renderer {
    let vol = volume_u8([48; 3], |x, y, z| {
        let d2 = (x as f64 - 20.0).powi(2) + (y as f64 - 24.0).powi(2) + (z as f64 - 12.0).powi(2);
        if (34..=40).contains(&z) || (ball && d2 <= 49.0) {
            200
        } else {
            0
        }
    });
    let tf = TransferFunction::new(
        vec![(0.0, 0.0), (100.0, 0.0), (150.0, 1.0), (255.0, 1.0)],
        vec![(0.0, [1.0; 3])],
    )
    .unwrap();
    Renderer::new(&vol, &tf, NanPolicy::Error).unwrap()
}

/// Lights travelling along `dirs` (view coordinates), white.
fn lighting(dirs: &[[f64; 3]]) -> Lighting {
    Lighting {
        lights: dirs
            .iter()
            .map(|&direction| Light {
                direction,
                color: [1.0; 3],
            })
            .collect(),
        material: Material {
            ambient: [0.1; 3],
            diffuse: [0.7; 3],
            specular: [0.2; 3],
            shininess: 10.0,
        },
        two_sided: false,
    }
}

/// Lit by `dirs`, shadows from the first light (bias 2) when `shadows`.
fn settings(dirs: &[[f64; 3]], shadows: bool) -> RenderSettings {
    RenderSettings {
        lighting: Some(lighting(dirs)),
        background: [0.0; 4],
        shadows: shadows.then(Shadows::default),
        ..Default::default()
    }
}

/// The light of the shadow scenes: travelling right as it goes deeper, 26.6° from the view.
const SIDE: [f64; 3] = [0.5, 0.0, 1.0];

fn views() -> Vec<View> {
    vec![
        View::builder().size(96, 96).build().unwrap(),
        View::builder()
            .rotate(Axis::Y, 20.0)
            .rotate(Axis::X, 12.0)
            .size(96, 96)
            .build()
            .unwrap(),
        View::builder()
            .rotate(Axis::Y, -30.0)
            .rotate(Axis::X, -25.0)
            .size(96, 96)
            .build()
            .unwrap(),
    ]
}

/// The error of a call that must fail (without printing the image of one that did not).
fn refusal<T>(r: shearwarp::Result<T>) -> String {
    match r {
        Ok(_) => panic!("not refused"),
        Err(e) => e.to_string(),
    }
}

fn rmse(a: &Image, b: &Image) -> f64 {
    compare(a, b).unwrap().rmse
}

fn luma(img: &Image, x: usize, y: usize) -> f32 {
    img.data[y * img.width + x][0]
}

#[test]
fn shadows_match_the_ray_caster_with_shadow_rays() {
    let r = scene(true);
    let rc = RayCastSettings::reference();
    for (vi, v) in views().iter().enumerate() {
        let (mut lit, mut plain) = (settings(&[SIDE], true), settings(&[SIDE], false));
        // The last view under a coloured light (three colour channels composited).
        if vi == 2 {
            for s in [&mut lit, &mut plain] {
                s.lighting.as_mut().unwrap().lights[0].color = [1.0, 0.7, 0.4];
            }
        }
        let rc_lit = r.raycast(v, &lit, &rc).unwrap();
        let rc_plain = r.raycast(v, &plain, &rc).unwrap();
        // The shadow is there: the shadowed reference differs from the unshadowed one.
        let shadow = rmse(&rc_lit, &rc_plain);
        assert!(
            shadow > 0.03,
            "view {vi}: the shadow changes little ({shadow})"
        );
        let mut first = f64::INFINITY;
        for (ss, zs) in [(1, 1), (2, 1), (2, 2)] {
            let sw = r
                .render(
                    v,
                    &RenderSettings {
                        supersample: ss,
                        slice_samples: zs,
                        ..lit.clone()
                    },
                )
                .unwrap();
            let e = rmse(&sw, &rc_lit);
            // Shear-warp's own error without shadows, for scale.
            let sw_plain = r
                .render(
                    v,
                    &RenderSettings {
                        supersample: ss,
                        slice_samples: zs,
                        ..plain.clone()
                    },
                )
                .unwrap();
            let e_plain = rmse(&sw_plain, &rc_plain);
            if zs > 1 {
                // Planes between the slices sample the image more finely than the shadow
                // buffer (one plane per slice, one sample per voxel): the shadow's own error
                // stays, but refining never makes the image worse.
                assert!(
                    e < first,
                    "view {vi} ss{ss}-z{zs}: error {e}, {first} at ss1"
                );
                continue;
            }
            first = first.min(e);
            // Shadows add at most a tenth of the shadow's own size to the error.
            assert!(
                e < e_plain + 0.1 * shadow,
                "view {vi} ss{ss}-z{zs}: error {e} against the shadow's {shadow}, unshadowed {e_plain}"
            );
        }
    }
}

#[test]
fn the_shadow_falls_where_the_light_casts_it() {
    // Looking along z, voxel (x, y) at pixel (2x, 2y). The ball's shadow on the wall's front
    // face (z 34) is the ball moved 0.5·(34 − 12) = 11 voxels right: centre x 31, y 24.
    let r = scene(true);
    let v = &views()[0];
    let sw = r.render(v, &settings(&[SIDE], true)).unwrap();
    let plain = r.render(v, &settings(&[SIDE], false)).unwrap();
    // On the wall, in the shadow beside the ball (x 33, beyond the ball's x ≤ 27): only the
    // ambient term is left.
    let (x, y) = (66, 48);
    assert!(
        luma(&sw, x, y) < 0.3 * luma(&plain, x, y),
        "in the shadow: {} against {}",
        luma(&sw, x, y),
        luma(&plain, x, y)
    );
    // Outside it: above the ball's shadow (y 10), and right of it (x 42): unchanged.
    for (x, y) in [(66, 20), (84, 48)] {
        let (a, b) = (luma(&sw, x, y), luma(&plain, x, y));
        assert!((a - b).abs() < 1e-4, "({x}, {y}) lit: {a} against {b}");
        assert!(b > 0.3, "({x}, {y}) is on the lit wall: {b}");
    }
    // The ball, lit from the front, is not shadowed by the wall behind it.
    let (a, b) = (luma(&sw, 40, 48), luma(&plain, 40, 48));
    assert!((a - b).abs() < 1e-4, "ball: {a} against {b}");
}

#[test]
fn a_light_nothing_blocks_leaves_the_classic_image() {
    // A second light, the shadow light, of zero colour: its share is zero, so the shadowed
    // compositor must give the classic compositor's image, with early termination, depth
    // cueing and a crop.
    let r = scene(true);
    for v in views() {
        // Grey light (one colour channel composited) and coloured light (three).
        for ((max_opacity, depth_cue, crop), colour) in [
            (1.0, None, false),
            (0.95, None, false),
            (
                0.9,
                Some(DepthCue {
                    front: 1.2,
                    density: 0.8,
                }),
                true,
            ),
        ]
        .into_iter()
        .flat_map(|c| [(c, [1.0; 3]), (c, [1.0, 0.6, 0.3])])
        {
            let mut base = settings(&[[-0.2, 0.1, 1.0], SIDE], false);
            base.lighting.as_mut().unwrap().lights[0].color = colour;
            base.lighting.as_mut().unwrap().lights[1].color = [0.0; 3];
            base.max_opacity = max_opacity;
            base.depth_cue = depth_cue;
            // Planes between the slices (and beyond the outer ones) with the cut.
            base.slice_samples = if crop { 2 } else { 1 };
            if crop {
                base.clip = Clip {
                    crop: Some(Crop::parse("4:40,:,2:").unwrap()),
                    planes: vec![],
                };
            }
            let shadowed = RenderSettings {
                shadows: Some(Shadows { light: 1, bias: 1 }),
                ..base.clone()
            };
            let a = r.render(&v, &shadowed).unwrap();
            let b = r.render(&v, &base).unwrap();
            let e = compare(&a, &b).unwrap();
            assert!(e.max_abs < 2e-5, "{max_opacity} {crop} {colour:?}: {e:?}");
            // And 2× within slices with three planes per slice spacing.
            let [a, b] = [&shadowed, &base].map(|s| {
                let s = RenderSettings {
                    supersample: 2,
                    slice_samples: 3,
                    ..s.clone()
                };
                r.render(&v, &s).unwrap()
            });
            let e = compare(&a, &b).unwrap();
            assert!(
                e.max_abs < 2e-5,
                "ss2-z3 {max_opacity} {crop} {colour:?}: {e:?}"
            );
            assert!(b.data.iter().filter(|p| p[3] > 0.5).count() > 1000);
        }
    }
}

#[test]
fn a_light_along_the_view_shadows_nothing_the_viewer_sees() {
    // Every point the viewer sees, the light (from behind the viewer) reaches unblocked, so
    // on opaque surfaces shadows darken only what the partly transparent samples at their
    // edges take from the light, as the reference does; a light from the side darkens the
    // wall's shadow.
    let r = scene(true);
    for (vi, v) in views().iter().enumerate() {
        let along = |sh| r.render(v, &settings(&[[0.0, 0.0, 1.0]], sh)).unwrap();
        let (a, b) = (along(true), along(false));
        let n = a.data.len() as f64;
        let mean = |x: &Image, y: &Image| {
            x.data
                .iter()
                .zip(&y.data)
                .map(|(p, q)| (p[0] - q[0]).abs() as f64)
                .sum::<f64>()
                / n
        };
        let d = mean(&a, &b);
        let side = |sh| r.render(v, &settings(&[SIDE], sh)).unwrap();
        let ds = mean(&side(true), &side(false));
        // What the reference darkens: the light crossing the partly transparent samples
        // interpolation makes at a surface, as the viewing ray does.
        let rc = RayCastSettings::reference();
        let ra = r
            .raycast(v, &settings(&[[0.0, 0.0, 1.0]], true), &rc)
            .unwrap();
        let rb = r
            .raycast(v, &settings(&[[0.0, 0.0, 1.0]], false), &rc)
            .unwrap();
        let dr = mean(&ra, &rb);
        assert!(
            (d - dr).abs() < 0.25 * dr + 5e-4 && d < 0.1 * ds,
            "view {vi}: along the view {d} (reference {dr}), from the side {ds}"
        );
    }
}

#[test]
fn cut_away_voxels_cast_no_shadow() {
    // Cropping the ball away (x ≥ 28 keeps the wall's right part only) gives the image of
    // the wall alone with the same crop.
    let crop = Clip {
        crop: Some(Crop::parse("28:,:,:").unwrap()),
        planes: vec![],
    };
    let s = RenderSettings {
        clip: crop,
        ..settings(&[SIDE], true)
    };
    for v in views() {
        let a = scene(true).render(&v, &s).unwrap();
        let b = scene(false).render(&v, &s).unwrap();
        let e = compare(&a, &b).unwrap();
        assert!(e.max_abs < 1e-6, "{e:?}");
        // And without the crop the ball's shadow is on that part of the wall.
        let uncut = RenderSettings {
            clip: Clip::default(),
            ..s.clone()
        };
        let [full, wall] = [true, false].map(|ball| scene(ball).render(&v, &uncut).unwrap());
        assert!(rmse(&full, &wall) > 0.02);
    }
}

#[test]
fn early_termination_changes_shadows_by_at_most_what_it_leaves_out() {
    let r = scene(true);
    for v in views() {
        let a = r.render(&v, &settings(&[SIDE], true)).unwrap();
        let b = r
            .render(
                &v,
                &RenderSettings {
                    max_opacity: 0.98,
                    ..settings(&[SIDE], true)
                },
            )
            .unwrap();
        let e = compare(&a, &b).unwrap();
        // What a pixel leaves out past 0.98, and what a light ray leaves out past it.
        assert!(e.max_abs <= 0.04 + 1e-6, "{e:?}");
    }
}

#[test]
fn shadow_settings_are_refused_with_the_reason() {
    let r = scene(true);
    let v = &views()[0];
    let refused = |s: RenderSettings, why: &str| {
        let e = refusal(r.render(v, &s));
        assert!(e.contains(why), "{e}");
        let e = r.raycast(v, &s, &RayCastSettings::reference());
        let e = refusal(e);
        assert!(e.contains(why), "{e}");
    };
    let lit = settings(&[SIDE], true);
    refused(settings(&[[1.0, 0.0, 0.5]], true), "within 45°");
    refused(
        RenderSettings {
            lighting: None,
            ..lit.clone()
        },
        "shadows need lighting",
    );
    refused(
        RenderSettings {
            shadows: Some(Shadows { light: 1, bias: 2 }),
            ..lit.clone()
        },
        "shadow light 1",
    );
    refused(
        RenderSettings {
            shadows: Some(Shadows { light: 0, bias: 0 }),
            ..lit.clone()
        },
        "shadow bias 0",
    );
    refused(
        RenderSettings {
            interp: Interp::Nearest,
            ..lit.clone()
        },
        "bilinear",
    );
    refused(
        RenderSettings {
            preintegrated: true,
            ..lit.clone()
        },
        "pre-integrated",
    );
    // Within 45° of the view but crossing the slices nearly along them: the view is 40°
    // from x, its principal axis, and the light 40° further from it.
    let v = View::builder()
        .rotate(Axis::Y, 50.0)
        .size(64, 64)
        .build()
        .unwrap();
    let e = r.render(&v, &settings(&[[-0.64, 0.0, 0.77]], true));
    let e = refusal(e);
    assert!(e.contains("principal axis"), "{e}");
}
