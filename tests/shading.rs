//! Shading, depth cueing, normals and scene files, against values computed by hand.

mod common;
use common::{volume_u8, Rng};
use shearwarp::shading::{normal_index, normal_of, ShadeTable, NORMAL_COUNT};
use shearwarp::{
    Axis, ClassifyOptions, DepthCue, Light, Lighting, Material, NanPolicy, Phantom,
    RayCastSettings, RenderSettings, Renderer, SampleType, Scene, TransferFunction, View,
};

fn white_step(threshold: f64) -> TransferFunction {
    TransferFunction::new(
        vec![
            (0.0, 0.0),
            (threshold, 0.0),
            (threshold + 1.0, 1.0),
            (255.0, 1.0),
        ],
        vec![(0.0, [1.0; 3]), (255.0, [1.0; 3])],
    )
    .unwrap()
}

fn shaded() -> ClassifyOptions {
    ClassifyOptions {
        nan: NanPolicy::Error,
        shading: true,
        max_memory: None,
    }
}

fn headlight(m: Material) -> Lighting {
    Lighting {
        // Travelling into the screen: toward the light is toward the viewer.
        lights: vec![Light {
            direction: [0.0, 0.0, 1.0],
            color: [1.0; 3],
        }],
        material: m,
        two_sided: false,
    }
}

#[test]
fn sphere_lit_head_on_is_brightest_at_its_centre_with_the_phong_value() {
    // A smooth radial ramp (value 128 at radius 20 around voxel (32, 32, 32), 10 per voxel),
    // so that gradients are radial everywhere, not the staircase of a voxelised ball.
    let n = 64;
    let vol = volume_u8([n; 3], |x, y, z| {
        let d = |a: usize| a as f64 - 32.0;
        let r = (d(x).powi(2) + d(y).powi(2) + d(z).powi(2)).sqrt();
        (128.0 + 10.0 * (20.0 - r)).clamp(0.0, 255.0) as u8
    });
    let r = Renderer::new(&vol, &white_step(127.0), shaded()).unwrap();
    let m = Material {
        ambient: [0.1; 3],
        diffuse: [0.4; 3],
        specular: [0.3; 3],
        shininess: 1.0,
    };
    let s = RenderSettings {
        lighting: Some(headlight(m)),
        background: [0.0; 4],
        ..Default::default()
    };
    let img = r
        .render(&View::builder().size(n, n).build().unwrap(), &s)
        .unwrap();
    // By hand: n·l = n·h = 1 at the point facing the viewer, so I = A + D + S.
    let want = 0.1 + 0.4 + 0.3;
    let (mut best, mut at) = (0.0f32, (0, 0));
    for y in 0..n {
        for x in 0..n {
            let p = img.get(x, y);
            assert!(p.iter().all(|c| c.is_finite()));
            if p[0] > best {
                best = p[0];
                at = (x, y);
            }
        }
    }
    // Voxel i projects to pixel i, so the centre is pixel (32, 32). Quantised normals make a
    // small plateau of equally bright pixels around it: all of them lie near the centre.
    let c = 32.0;
    let mut far = 0.0f64;
    for y in 0..n {
        for x in 0..n {
            if img.get(x, y)[0] >= best - 1e-4 {
                far = far.max(((x as f64 - c).powi(2) + (y as f64 - c).powi(2)).sqrt());
            }
        }
    }
    eprintln!("brightest {best} first at {at:?}, plateau radius {far}");
    assert!(
        far <= 2.5,
        "a brightest pixel lies {far} px from the centre"
    );
    assert!(
        (best as f64 - want).abs() < 3e-3,
        "brightest {best}, want {want}"
    );
    let centre = img.get(32, 32)[0] as f64;
    assert!((centre - want).abs() < 5e-3, "centre {centre}, want {want}");
    // 12 px off centre the normal is asin(12/20.5) ≈ 36° from the view: I = A + (D+S)·cos.
    let off = img.get(44, 32)[0] as f64;
    let cos = (1.0 - (12.0f64 / 20.5).powi(2)).sqrt();
    assert!(
        (off - (0.1 + 0.7 * cos)).abs() < 0.03,
        "off-centre {off}, want {}",
        0.1 + 0.7 * cos
    );
}

#[test]
fn rgb_lights_shade_each_channel() {
    let n = 32;
    let vol = Phantom::Sphere.volume(n, SampleType::U8).unwrap();
    let r = Renderer::new(&vol, &white_step(127.0), shaded()).unwrap();
    let mut l = headlight(Material {
        ambient: [0.2; 3],
        diffuse: [0.5; 3],
        specular: [0.0; 3],
        shininess: 1.0,
    });
    l.lights[0].color = [1.0, 0.0, 0.5];
    let s = RenderSettings {
        lighting: Some(l),
        ..Default::default()
    };
    let p = r
        .render(&View::builder().size(n, n).build().unwrap(), &s)
        .unwrap()
        .get(n / 2, n / 2);
    assert!((p[0] - 0.7).abs() < 5e-3, "{p:?}");
    assert!((p[1] - 0.2).abs() < 1e-6, "{p:?}");
    assert!((p[2] - 0.45).abs() < 5e-3, "{p:?}");
}

#[test]
fn zero_gradient_voxels_shade_to_ambient_and_nothing_is_nan() {
    // A constant volume: every gradient is zero (inside by the difference, on the outer layer
    // by VolPack's rule), so every covered pixel shows the ambient term alone.
    let vol = volume_u8([16, 16, 16], |_, _, _| 200);
    let r = Renderer::new(&vol, &white_step(100.0), shaded()).unwrap();
    let amb = 0.23;
    let s = RenderSettings {
        lighting: Some(headlight(Material {
            ambient: [amb; 3],
            diffuse: [0.6; 3],
            specular: [0.4; 3],
            shininess: 20.0,
        })),
        background: [0.0; 4],
        ..Default::default()
    };
    for view in [
        View::builder().size(16, 16).build().unwrap(),
        View::builder()
            .rotate(Axis::Y, 37.0)
            .rotate(Axis::X, 21.0)
            .size(40, 40)
            .build()
            .unwrap(),
    ] {
        let img = r.render(&view, &s).unwrap();
        let mut covered = 0;
        for p in &img.data {
            assert!(p.iter().all(|c| c.is_finite()), "{p:?}");
            if p[3] > 0.999 {
                covered += 1;
                assert!((p[0] as f64 - amb).abs() < 1e-5, "{p:?}");
            }
        }
        assert!(covered > 50);
    }
    assert_eq!(normal_index([0.0; 3]), 0);
    assert_eq!(normal_index([f32::NAN, 1.0, 0.0]), 0);
    let t = ShadeTable::new(
        &headlight(Material {
            ambient: [amb; 3],
            ..Material::default()
        }),
        glam::DMat3::IDENTITY,
    );
    assert_eq!(t.entries()[0][0][..3], [amb as f32; 3]);
    assert_eq!(t.entries()[0][1][..3], [0.0; 3]);
}

#[test]
fn depth_cue_front_to_back_ratio_is_exp_minus_density() {
    // An opaque one-voxel sheet on the z = 0 face sits on the front plane of the view window
    // (depth 0); turned 180° about y it sits on the back plane (depth 1).
    let n = 32;
    let vol = volume_u8([n; 3], |_, _, z| if z == 0 { 255 } else { 0 });
    let tf = white_step(100.0);
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    for density in [0.3, 1.5, 4.0] {
        let s = RenderSettings {
            depth_cue: Some(DepthCue {
                front: 0.9,
                density,
            }),
            background: [0.0; 4],
            ..Default::default()
        };
        let front = View::builder().size(n, n).build().unwrap();
        let back = front.rotated(Axis::Y, 180.0);
        let f = r.factorize(&front).unwrap();
        assert!(f.depth_of([5.0, 5.0, 0.0]).abs() < 1e-12);
        let b = r.factorize(&back).unwrap();
        assert!((b.depth_of([5.0, 5.0, 0.0]) - 1.0).abs() < 1e-12);
        let i_front = r.render(&front, &s).unwrap().get(n / 2, n / 2)[0] as f64;
        let i_back = r.render(&back, &s).unwrap().get(n / 2, n / 2)[0] as f64;
        assert!((i_front - 0.9).abs() < 1e-5, "front {i_front}");
        let ratio = i_back / i_front;
        assert!(
            (ratio - (-density).exp()).abs() < 1e-5,
            "density {density}: ratio {ratio}, want {}",
            (-density).exp()
        );
    }
}

#[test]
fn depth_cue_matches_per_sample_fog_on_an_oblique_view() {
    // The compositor splits the fog into a slice factor and a pixel factor; compare with a
    // direct per-sample evaluation on a thin oblique sheet seen through one sample per ray.
    // Turned about two axes, so that depth varies along both intermediate axes.
    let n = 24;
    let vol = volume_u8([n; 3], |_, _, z| if z == 10 { 255 } else { 0 });
    let r = Renderer::new(&vol, &white_step(100.0), NanPolicy::Error).unwrap();
    let view = View::builder()
        .rotate(Axis::Y, 20.0)
        .rotate(Axis::X, 15.0)
        .size(n, n)
        .build()
        .unwrap();
    let dc = DepthCue {
        front: 1.0,
        density: 2.0,
    };
    let s = RenderSettings {
        depth_cue: Some(dc),
        background: [0.0; 4],
        ..Default::default()
    };
    let f = r.factorize(&view).unwrap();
    assert_eq!(f.axis, 2);
    let [du, dv, _, _] = f.depth_coefficients();
    assert!(
        du.abs() > 0.01 && dv.abs() > 0.01,
        "depth along u {du}, v {dv}"
    );
    let inter = r.intermediate(&f, &s).unwrap();
    let plain = r
        .intermediate(
            &f,
            &RenderSettings {
                depth_cue: None,
                ..s.clone()
            },
        )
        .unwrap();
    let mut checked = 0;
    for v in 0..inter.height {
        for u in 0..inter.width {
            let (a, b) = (inter.get(u, v), plain.get(u, v));
            if b[3] < 0.5 {
                continue;
            }
            // Voxel (i, j, 10) lands at u = i + s_i·10 + t_i; its depth:
            let (i, j) = (
                u as f64 - f.slice_offset(10)[0],
                v as f64 - f.slice_offset(10)[1],
            );
            let depth = f.depth_of([i, j, 10.0]);
            let want = b[0] as f64 * dc.factor(depth);
            assert!(
                (a[0] as f64 - want).abs() < 1e-4,
                "({u},{v}): {} vs {want}",
                a[0]
            );
            checked += 1;
        }
    }
    assert!(checked > 100);
}

#[test]
fn normals_round_trip_within_the_grid_resolution() {
    let mut rng = Rng(3);
    let mut worst: f64 = 0.0;
    for _ in 0..20000 {
        let g = [
            rng.range(-1.0, 1.0) as f32,
            rng.range(-1.0, 1.0) as f32,
            rng.range(-1.0, 1.0) as f32,
        ];
        let len = (g.iter().map(|x| (x * x) as f64).sum::<f64>()).sqrt();
        if len < 1e-3 {
            continue;
        }
        let i = normal_index(g);
        assert!(i > 0 && (i as usize) < NORMAL_COUNT);
        let n = normal_of(i);
        let dot = (0..3).map(|c| n[c] * g[c] as f64 / len).sum::<f64>();
        worst = worst.max(dot.clamp(-1.0, 1.0).acos().to_degrees());
    }
    // Measured: 3.68° (the octahedral map's folded corners are its coarsest part).
    assert!(worst < 4.0, "worst quantisation error {worst}°");
    // Axes and equator directions are exact.
    for g in [
        [1.0, 0.0, 0.0],
        [0.0, -1.0, 0.0],
        [0.0, 0.0, 1.0],
        [0.0, 0.0, -1.0],
    ] {
        let n = normal_of(normal_index(g));
        assert_eq!(n.map(|x| x as f32), g);
    }
    let n = normal_of(normal_index([1.0, 1.0, 0.0]));
    assert_eq!(n[2], 0.0);
}

#[test]
fn scene_files_round_trip() {
    let demo = Scene::demo();
    let text = demo.to_toml();
    assert_eq!(
        Scene::from_toml(&text, std::path::Path::new(".")).unwrap(),
        demo
    );
    let shipped =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/volpack-example.toml");
    let s = Scene::load(&shipped).unwrap();
    // It names brainsmall.den beside it and is otherwise the demo.
    assert_eq!(
        s.volume.path.as_deref(),
        Some(shipped.parent().unwrap().join("brainsmall.den").as_path())
    );
    let mut no_path = s.clone();
    no_path.volume.path = None;
    assert_eq!(no_path, demo);
    let again = Scene::from_toml(&s.to_toml(), std::path::Path::new("/elsewhere")).unwrap();
    assert_eq!(again, s, "absolute paths are kept");
    assert!(Scene::from_toml("[view]\nbogus = 1\n", std::path::Path::new(".")).is_err());
}

/// The light's direction is the direction it travels (VolPack's and VTK's convention), in eye
/// space with x to the right: `--light 1,0,0.3` (as the CLI and a scene file give it) lights
/// a ball's left side, `-1,0,0.3` its right.
#[test]
fn a_light_travelling_right_lights_the_left_side() {
    let n = 48;
    let vol = volume_u8([n; 3], |x, y, z| {
        let d = |a: usize| a as f64 - 24.0;
        let r = (d(x).powi(2) + d(y).powi(2) + d(z).powi(2)).sqrt();
        (128.0 + 10.0 * (15.0 - r)).clamp(0.0, 255.0) as u8
    });
    let r = Renderer::new(&vol, &white_step(127.0), shaded()).unwrap();
    let sides = |light: &str| {
        let sc = Scene {
            lights: vec![shearwarp::scene::LightSpec::parse(light).unwrap()],
            ..Scene::default()
        };
        let mut s = sc.settings().unwrap();
        s.background = [0.0; 4];
        let img = r
            .render(&View::builder().size(n, n).build().unwrap(), &s)
            .unwrap();
        let half = |xs: std::ops::Range<usize>| -> f32 {
            xs.flat_map(|x| (0..n).map(move |y| (x, y)))
                .map(|(x, y)| img.get(x, y)[0])
                .sum()
        };
        (half(0..n / 2), half(n / 2..n))
    };
    let (left, right) = sides("1,0,0.3");
    assert!(left > 1.5 * right, "1,0,0.3: left {left}, right {right}");
    let (left, right) = sides("-1,0,0.3");
    assert!(right > 1.5 * left, "-1,0,0.3: left {left}, right {right}");
}

#[test]
fn lighting_is_switched_on_by_the_render_settings_alone() {
    // A renderer built without normals lights a frame as one built with them, bitwise (it
    // classifies the volume again with normals on the first lit frame, and keeps both);
    // unlit frames and a new transfer function stay as they were.
    let n = 40;
    let vol = volume_u8([n, n - 4, n - 8], |x, y, z| {
        let d = |a: usize, c: f64| a as f64 - c;
        let r = (d(x, 20.0).powi(2) + d(y, 18.0).powi(2) + d(z, 16.0).powi(2)).sqrt();
        (128.0 + 12.0 * (14.0 - r)).clamp(0.0, 255.0) as u8
    });
    let view = View::builder()
        .rotate(Axis::Y, 35.0)
        .rotate(Axis::X, -20.0)
        .size(80, 72)
        .build()
        .unwrap();
    let lit = RenderSettings {
        lighting: Some(Lighting {
            lights: vec![Light {
                direction: [0.4, 0.3, 1.0],
                color: [1.0; 3],
            }],
            material: Material {
                ambient: [0.1; 3],
                diffuse: [0.6; 3],
                specular: [0.3; 3],
                shininess: 8.0,
            },
            two_sided: false,
        }),
        ..Default::default()
    };
    let plain = RenderSettings::default();
    for tf in [white_step(127.0), white_step(160.0)] {
        let mut late = Renderer::new(&vol, &white_step(100.0), NanPolicy::Error).unwrap();
        late.set_transfer_function(&tf).unwrap();
        let eager = Renderer::new(&vol, &tf, shaded()).unwrap();
        let before = late.memory_bytes();
        let unlit = late.render(&view, &plain).unwrap();
        let a = late.render(&view, &lit).unwrap();
        assert!(late.memory_bytes() > before, "the normals were made");
        assert!(
            a.data == eager.render(&view, &lit).unwrap().data,
            "lit frame"
        );
        assert!(a.data != unlit.data, "lighting changed the frame");
        assert!(late.render(&view, &plain).unwrap().data == unlit.data);
        // Ray caster too.
        let rc = RayCastSettings {
            step: 0.5,
            ..RayCastSettings::reference()
        };
        assert!(
            late.raycast(&view, &lit, &rc).unwrap().data
                == eager.raycast(&view, &lit, &rc).unwrap().data
        );
        // A new transfer function reaches the lit classification as well.
        late.set_transfer_function(&white_step(200.0)).unwrap();
        let fresh = Renderer::new(&vol, &white_step(200.0), shaded()).unwrap();
        assert!(late.render(&view, &lit).unwrap().data == fresh.render(&view, &lit).unwrap().data);
    }
}
