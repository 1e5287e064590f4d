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
                let mut worst = 0.0f32;
                for (p, q) in a.data.iter().zip(&b.data) {
                    for c in 0..4 {
                        worst = worst.max((p[c] - q[c]).abs());
                    }
                }
                assert!(worst < 1e-5, "lit {lit} step {step}: {worst}");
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
    let vol = Phantom::MarschnerLobb.volume(32, SampleType::U8).unwrap();
    let tf = TransferFunction::new(
        vec![(0.0, 0.0), (127.0, 0.0), (128.0, 0.6), (255.0, 0.6)],
        vec![(0.0, [1.0; 3])],
    )
    .unwrap();
    let r = Renderer::new(
        &vol,
        &tf,
        ClassifyOptions {
            nan: NanPolicy::Error,
            shading: true,
        },
    )
    .unwrap();
    let s = RenderSettings {
        lighting: Some(lighting()),
        background: [0.0; 4],
        ..Default::default()
    };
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
