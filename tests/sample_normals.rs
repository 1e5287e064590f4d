//! Normals per sample (`RenderSettings::sample_normals`): a thin plate, the shape of the
//! skull's thin bones, shades in a grain one voxel wide when each voxel is shaded by its own
//! normal and the colours are interpolated; shaded by the normal of the interpolated
//! gradient it does not. Shear-warp (pre-integrated) and the ray caster take the same normal
//! for a segment, so shear-warp converges to the ray caster with normals per sample.

mod common;
use common::volume_u8;
use shearwarp::metrics::compare;
use shearwarp::{
    Axis, Light, Lighting, Material, NanPolicy, RayCastSettings, RenderSettings, Renderer,
    TransferFunction, View,
};

/// A plate about 1.5 voxels thick through the middle of a 40³ volume, tilted off every
/// axis: the value falls off as a Gaussian of the distance to its plane, so the gradient
/// turns over inside it, as in a thin bone one or two voxels across.
fn plate() -> Renderer {
    let n = [0.6f64, 0.3, 0.75];
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let vol = volume_u8([40; 3], |x, y, z| {
        let p = [x as f64 - 19.5, y as f64 - 19.5, z as f64 - 19.5];
        let d = (p[0] * n[0] + p[1] * n[1] + p[2] * n[2]) / len;
        let r = ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) - d * d).sqrt();
        if r > 15.0 {
            return 0;
        }
        (250.0 * (-(d / 0.9).powi(2)).exp()) as u8
    });
    let tf = TransferFunction::new(
        vec![(0.0, 0.0), (90.0, 0.0), (130.0, 0.8), (255.0, 0.8)],
        vec![(0.0, [1.0; 3])],
    )
    .unwrap();
    Renderer::new(&vol, &tf, NanPolicy::Error).unwrap()
}

fn lit(sample_normals: bool) -> RenderSettings {
    RenderSettings {
        lighting: Some(Lighting {
            lights: vec![Light {
                direction: [0.3, 0.3, 1.0],
                color: [1.0; 3],
            }],
            material: Material::default(),
            two_sided: false,
        }),
        preintegrated: true,
        sample_normals,
        background: [0.0; 4],
        ..Default::default()
    }
}

fn view() -> View {
    View::builder()
        .rotate(Axis::X, 20.0)
        .rotate(Axis::Y, -25.0)
        .size(120, 120)
        .build()
        .unwrap()
}

/// The grain over the plate's face away from its rim (the pixels whose 7×7 neighbourhood is
/// all nearly opaque): the mean absolute second difference of the luminance across and down
/// the image, which a shading that varies smoothly leaves near zero.
fn grain(img: &shearwarp::Image) -> f64 {
    let (w, h) = (img.width, img.height);
    let lum = |x: usize, y: usize| {
        let p = img.data[y * w + x];
        (p[0] + p[1] + p[2]) as f64 / 3.0
    };
    let opaque = |x: usize, y: usize| img.data[y * w + x][3] > 0.9;
    let (mut sum, mut n) = (0.0, 0usize);
    for y in 3..h - 3 {
        for x in 3..w - 3 {
            if (0..7).all(|dy| (0..7).all(|dx| opaque(x + dx - 3, y + dy - 3))) {
                sum += (lum(x - 1, y) - 2.0 * lum(x, y) + lum(x + 1, y)).abs();
                sum += (lum(x, y - 1) - 2.0 * lum(x, y) + lum(x, y + 1)).abs();
                n += 2;
            }
        }
    }
    assert!(n > 2000, "the plate's face covers {} pixel pairs", n);
    sum / n as f64
}

#[test]
fn a_thin_plate_shades_without_the_voxel_grain() {
    let r = plate();
    let v = view();
    let rc = RayCastSettings {
        step: 0.25,
        ..RayCastSettings::preintegrated_reference()
    };
    let grains: Vec<[f64; 2]> = [false, true]
        .iter()
        .map(|&sn| {
            let s = RenderSettings {
                supersample: 2,
                slice_samples: 2,
                ..lit(sn)
            };
            [
                grain(&r.render(&v, &s).unwrap()),
                grain(&r.raycast(&v, &s, &rc).unwrap()),
            ]
        })
        .collect();
    let ([sw_voxel, rc_voxel], [sw_sample, rc_sample]) = (grains[0], grains[1]);
    // Both renderers, shear-warp sampling as densely as the ray caster's rays (two samples
    // per voxel within slices and along the ray): the face's luminance varies at least twice
    // as much with the voxels' own normals as with normals per sample.
    assert!(
        sw_sample < 0.5 * sw_voxel,
        "shear-warp: per sample {sw_sample}, per voxel {sw_voxel}"
    );
    assert!(
        rc_sample < 0.5 * rc_voxel,
        "ray caster: per sample {rc_sample}, per voxel {rc_voxel}"
    );
}

#[test]
fn shear_warp_with_normals_per_sample_converges_to_the_ray_caster_with_them() {
    let r = plate();
    let v = view();
    let s = lit(true);
    let reference = r
        .raycast(&v, &s, &RayCastSettings::preintegrated_reference())
        .unwrap();
    let err = |ss: usize, z: usize| {
        let s = RenderSettings {
            supersample: ss,
            slice_samples: z,
            ..s.clone()
        };
        compare(&r.render(&v, &s).unwrap(), &reference)
            .unwrap()
            .rmse
    };
    let (e1, e2, e4) = (err(1, 1), err(2, 2), err(4, 4));
    assert!(
        e2 < 0.7 * e1 && e4 < 0.7 * e2,
        "ss1 {e1}, ss2-z2 {e2}, ss4-z4 {e4}"
    );
    // Against the reference without them, shear-warp with them is further off than with its
    // own: the two models differ by more than shear-warp's sampling at ss4-z4.
    let voxel_ref = r
        .raycast(&v, &lit(false), &RayCastSettings::preintegrated_reference())
        .unwrap();
    let s44 = RenderSettings {
        supersample: 4,
        slice_samples: 4,
        ..s.clone()
    };
    let cross = compare(&r.render(&v, &s44).unwrap(), &voxel_ref)
        .unwrap()
        .rmse;
    assert!(e4 < 0.5 * cross, "own reference {e4}, the voxels' {cross}");
}

#[test]
fn normals_per_sample_refuse_what_they_do_not_do() {
    let r = plate();
    let v = view();
    for (s, why) in [
        (
            RenderSettings {
                preintegrated: false,
                ..lit(true)
            },
            "pre-integrated",
        ),
        (
            RenderSettings {
                mode: shearwarp::Mode::Mip,
                preintegrated: false,
                ..lit(true)
            },
            "composite mode",
        ),
        (
            RenderSettings {
                interp: shearwarp::Interp::Nearest,
                preintegrated: false,
                ..lit(true)
            },
            "bilinear",
        ),
        (
            RenderSettings {
                preintegrated: false,
                shadows: Some(shearwarp::Shadows::default()),
                ..lit(true)
            },
            "shadows",
        ),
    ] {
        let e = r.render(&v, &s).unwrap_err().to_string();
        assert!(e.contains(why), "{why}: {e}");
    }
    // Without lighting there is nothing to shade: the image is the unlit one.
    let unlit = |sn: bool| RenderSettings {
        lighting: None,
        ..lit(sn)
    };
    assert_eq!(
        r.render(&v, &unlit(true)).unwrap().data,
        r.render(&v, &unlit(false)).unwrap().data
    );
}

#[test]
fn the_compare_report_runs_what_normals_per_sample_take() {
    use shearwarp::report::Method;
    let all = Method::standard_for(&lit(true));
    assert!(all.iter().any(|m| m.family() == "raycast"));
    assert!(all.iter().any(|m| m.family() == "shear-warp"));
    for m in &all {
        match *m {
            Method::ShearWarp {
                interp,
                preintegrated,
                ..
            } => assert!(
                interp == shearwarp::Interp::Bilinear && preintegrated,
                "{m:?}"
            ),
            Method::RayCast { interp, .. } => {
                assert_eq!(interp, shearwarp::Interp::Bilinear, "{m:?}")
            }
        }
    }
    // Unlit, the flag changes nothing: the standard list.
    let unlit = RenderSettings {
        lighting: None,
        ..lit(true)
    };
    assert_eq!(Method::standard_for(&unlit), Method::standard());
}
