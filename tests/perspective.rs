//! Perspective views: shear-warp against the perspective ray caster, the orthographic view
//! as the eye recedes, and what perspective does to sizes.

mod common;
use common::{blue_gold as tf, one_light};
use shearwarp::metrics::compare;
use shearwarp::{
    Axis, ClassifyOptions, DepthCue, Interp, NanPolicy, Phantom, Precision, RayCastSettings,
    RenderSettings, Renderer, SampleType, TransferFunction, View,
};

fn lit() -> RenderSettings {
    RenderSettings {
        lighting: Some(one_light()),
        depth_cue: Some(DepthCue {
            front: 1.2,
            density: 0.8,
        }),
        max_opacity: 1.0,
        ..RenderSettings::default()
    }
}

fn reference(step: f64) -> RayCastSettings {
    RayCastSettings {
        interp: Interp::Bilinear,
        step,
        early_termination: false,
        precision: Precision::F64,
        preintegrated: false,
    }
}

fn renderer(n: usize) -> Renderer {
    let vol = Phantom::MarschnerLobb.volume(n, SampleType::U8).unwrap();
    Renderer::new(
        &vol,
        &tf(),
        ClassifyOptions {
            nan: NanPolicy::Error,
            shading: true,
            max_memory: None,
        },
    )
    .unwrap()
}

#[test]
fn perspective_shear_warp_follows_the_perspective_ray_caster() {
    let r = renderer(32);
    let s = lit();
    for (deg, fov) in [(0.0, 30.0), (30.0, 40.0), (50.0, 20.0), (120.0, 50.0)] {
        let builder = View::builder()
            .rotate(Axis::Y, deg)
            .rotate(Axis::X, 20.0)
            .size(128, 112);
        let ortho = builder.clone().build().unwrap();
        let view = builder.perspective(fov).build().unwrap();
        let sw = r.render(&view, &s).unwrap();
        let rc = r.raycast(&view, &s, &reference(0.25)).unwrap();
        let e = compare(&sw, &rc).unwrap();
        // The orthographic pair's error, at the same sampling, sets the bar.
        let o = compare(
            &r.render(&ortho, &s).unwrap(),
            &r.raycast(&ortho, &s, &reference(0.25)).unwrap(),
        )
        .unwrap();
        // And the perspective image is not the orthographic one.
        let apart = compare(&sw, &r.render(&ortho, &s).unwrap()).unwrap();
        eprintln!(
            "{deg} {fov}: perspective {:.4} orthographic {:.4} apart {:.4}",
            e.rmse, o.rmse, apart.rmse
        );
        assert!(
            e.rmse < 1.5 * o.rmse + 2e-3,
            "{deg} {fov}: {e:?} against {o:?}"
        );
        assert!(apart.rmse > 2.0 * e.rmse, "{deg} {fov}: {apart:?} {e:?}");
    }
}

#[test]
fn a_receding_eye_converges_to_the_orthographic_image() {
    let r = renderer(32);
    let s = lit();
    let builder = View::builder()
        .rotate(Axis::Y, 35.0)
        .rotate(Axis::X, -25.0)
        .size(96, 96);
    let ortho = r.render(&builder.clone().build().unwrap(), &s).unwrap();
    let mut last = f64::INFINITY;
    for fov in [40.0, 10.0, 2.0, 0.2, 0.01] {
        let view = builder.clone().perspective(fov).build().unwrap();
        let e = compare(&r.render(&view, &s).unwrap(), &ortho).unwrap();
        assert!(e.rmse < last, "{fov}: {e:?} after {last}");
        last = e.rmse;
    }
    // Two compositors, one set of samples: at 0.01° the slices' scales differ from 1 by
    // about 1e-4, and the images agree to well under a grey level.
    assert!(last < 1e-3, "{last}");
}

#[test]
fn nearer_things_look_larger() {
    // Two equal bright cubes, one near the front face and one near the back, side by side in
    // an axis-aligned view: orthographic, they are the same size; in perspective the near
    // one is larger by about the ratio of their distances from the eye.
    let n = 48;
    let mut data = vec![0u8; n * n * n];
    for (x0, z0) in [(8usize, 4usize), (30, 36)] {
        for z in z0..z0 + 8 {
            for y in 20..28 {
                for x in x0..x0 + 8 {
                    data[(z * n + y) * n + x] = 255;
                }
            }
        }
    }
    let vol =
        shearwarp::Volume::new([n, n, n], [1.0; 3], shearwarp::Samples::U8(data.into())).unwrap();
    let tf = TransferFunction::new(vec![(0.0, 0.0), (128.0, 1.0)], vec![(0.0, [1.0; 3])]).unwrap();
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).unwrap();
    let s = RenderSettings {
        background: [0.0; 4],
        ..RenderSettings::default()
    };
    let width = |img: &shearwarp::Image, half: std::ops::Range<usize>| {
        // Pixels of the middle row at half opacity or more, in one half of the image.
        let y = img.height / 2;
        half.filter(|&x| img.data[y * img.width + x][3] >= 0.5)
            .count() as f64
    };
    let size = 192;
    let view = |p: Option<f64>| {
        let b = View::builder().size(size, size);
        match p {
            Some(f) => b.perspective(f),
            None => b,
        }
        .build()
        .unwrap()
    };
    let o = r.render(&view(None), &s).unwrap();
    let (ol, or) = (width(&o, 0..size / 2), width(&o, size / 2..size));
    assert!((ol - or).abs() <= 1.0, "{ol} {or}");
    let fov = 40.0;
    let p = r.render(&view(Some(fov)), &s).unwrap();
    let (near, far) = (width(&p, 0..size / 2), width(&p, size / 2..size));
    // Eye 0.5 / tan 20° = 1.374 extents from the centre; a point at view depth z (extents)
    // and x voxels off the axis lands x·D/(D + z) of them off it. The near cube (left of the
    // axis) spans from its front face's outer edge to its back face's inner edge, the far one
    // (right) from its back face's inner edge to its front face's outer edge.
    let d = 0.5 / (fov / 2.0f64).to_radians().tan();
    let at = |x: f64, z: f64| x * d / (d + (z - 24.0) / 48.0);
    let want = (at(-16.5, 3.5) - at(-8.5, 11.5)).abs() / (at(13.5, 35.5) - at(5.5, 43.5));
    let got = near / far;
    assert!(
        (got / want - 1.0).abs() < 0.08,
        "near {near} far {far}: {got} against {want}"
    );
    // And both renderers agree on it.
    let rc = r.raycast(&view(Some(fov)), &s, &reference(0.5)).unwrap();
    let (rn, rf) = (width(&rc, 0..size / 2), width(&rc, size / 2..size));
    assert!(
        (rn - near).abs() <= 2.0 && (rf - far).abs() <= 2.0,
        "{rn} {rf} / {near} {far}"
    );
}

#[test]
fn what_perspective_views_do_not_take_is_refused_by_name() {
    let r = renderer(16);
    let view = View::builder()
        .size(32, 32)
        .perspective(30.0)
        .build()
        .unwrap();
    for (s, says) in [
        (
            RenderSettings {
                slice_samples: 2,
                ..RenderSettings::default()
            },
            "--slice-samples",
        ),
        (
            RenderSettings {
                preintegrated: true,
                ..RenderSettings::default()
            },
            "--preintegrated",
        ),
        (
            RenderSettings {
                mode: shearwarp::Mode::Mip,
                ..RenderSettings::default()
            },
            "composite mode only",
        ),
    ] {
        let e = r.render(&view, &s).unwrap_err().to_string();
        assert!(e.contains(says), "{e}");
    }
    // The eye inside the volume: refused, with what to do about it.
    let inside = View::builder()
        .size(32, 32)
        .perspective(150.0)
        .build()
        .unwrap();
    let e = r
        .render(&inside, &RenderSettings::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("eye is inside") && e.contains("--perspective"),
        "{e}"
    );
    let e = r
        .raycast(&inside, &RenderSettings::default(), &reference(1.0))
        .unwrap_err()
        .to_string();
    assert!(e.contains("eye is inside"), "{e}");
}

#[test]
fn a_scene_keeps_its_field_of_view() {
    let text = "[view]\nsize = [64, 48]\nperspective = 35.0\n";
    let sc = shearwarp::scene::Scene::from_toml(text, std::path::Path::new(".")).unwrap();
    assert_eq!(sc.view().unwrap().perspective(), Some(35.0));
    // Written back, read again: the same view; without the key, orthographic.
    let again =
        shearwarp::scene::Scene::from_toml(&sc.to_toml(), std::path::Path::new(".")).unwrap();
    assert_eq!(again.view().unwrap(), sc.view().unwrap());
    let ortho =
        shearwarp::scene::Scene::from_toml("[view]\nsize = [64, 48]\n", ".".as_ref()).unwrap();
    assert_eq!(ortho.view().unwrap().perspective(), None);
}
