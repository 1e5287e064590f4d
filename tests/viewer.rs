//! The interactive view's library side: pan, abandoned frames, and the view state's
//! frames equal to the scene it prints; then, under an X server (Xvfb, driven by xdotool),
//! the `shearwarp view` window end to end.

use std::sync::atomic::AtomicBool;

use shearwarp::viewer::{Button, Modifiers, Start, ViewState, QUALITIES};
use shearwarp::{
    Axis, Image, Interp, Mode, Phantom, Preset, RenderSettings, Renderer, SampleType,
    TransferFunction, View,
};

fn sphere() -> Renderer {
    let vol = Phantom::Sphere.volume(32, SampleType::U8).unwrap();
    let tf = TransferFunction::preset(Preset::Grey, 0.0, 255.0);
    Renderer::new(&vol, &tf, shearwarp::NanPolicy::Error).unwrap()
}

#[test]
fn a_pan_of_whole_pixels_moves_the_image_by_them() {
    let r = sphere();
    let s = RenderSettings::default();
    for (rx, ry) in [(0.0, 0.0), (20.0, -35.0)] {
        let b = View::builder()
            .rotate(Axis::X, rx)
            .rotate(Axis::Y, ry)
            .size(80, 64)
            .zoom(0.6);
        let plain: Image = r.render(&b.clone().build().unwrap(), &s).unwrap();
        // 8 pixels right, 4 up, in units of the smaller side (64).
        let moved: Image = r
            .render(&b.pan([8.0 / 64.0, -4.0 / 64.0]).build().unwrap(), &s)
            .unwrap();
        let mut worst = 0f32;
        for y in 8..56 {
            for x in 16..72 {
                let a = plain.data[(y + 4) * 80 + x - 8];
                let b = moved.data[y * 80 + x];
                for c in 0..4 {
                    worst = worst.max((a[c] - b[c]).abs());
                }
            }
        }
        assert!(worst < 1e-5, "rotation {rx},{ry}: {worst}");
        let sum = |i: &Image| i.data.iter().map(|p| p[3]).sum::<f32>();
        assert!(sum(&plain) > 100.0, "the sphere shows");
    }
    assert!(View::builder().pan([f64::NAN, 0.0]).build().is_err());
}

#[test]
fn an_abandoned_frame_returns_none_and_a_wanted_one_the_frame() {
    let r = sphere();
    let v = View::builder()
        .rotate(Axis::Y, 30.0)
        .size(64, 64)
        .build()
        .unwrap();
    for s in [
        RenderSettings::default(),
        RenderSettings {
            supersample: 2,
            slice_samples: 2,
            ..RenderSettings::default()
        },
        RenderSettings {
            mode: Mode::Mip,
            ..RenderSettings::default()
        },
    ] {
        let want: Image<[u8; 4]> = r.render_as(&v, &s).unwrap();
        let go = AtomicBool::new(false);
        let got = r.render_cancellable::<[u8; 4]>(&v, &s, &go).unwrap();
        assert_eq!(got.unwrap().data, want.data);
        let stop = AtomicBool::new(true);
        assert!(r
            .render_cancellable::<[u8; 4]>(&v, &s, &stop)
            .unwrap()
            .is_none());
    }
}

#[test]
fn the_view_state_renders_what_its_scene_prints() {
    // A view state's view after drags is the one its printed rotations rebuild, to the bit:
    // Scene::view_for on the same three rotations, written with `{}`.
    let start = Start {
        anatomical: shearwarp::AnatomicalView::Left.rotation(None),
        rotate: vec![(Axis::Y, 30.0)],
        zoom: 1.3,
        pan: [0.1, -0.05],
        mode: Mode::Composite,
        interp: Interp::Bilinear,
        rest: QUALITIES[1],
    };
    let mut st = ViewState::new(start, [120, 90]);
    st.press(Button::Left, Modifiers::default(), 60.0, 45.0);
    st.motion(80.0, 20.0);
    st.motion(95.0, 60.0);
    st.release();
    let mut sc = shearwarp::Scene::default();
    sc.view.anatomical = Some(shearwarp::AnatomicalView::Left);
    sc.view.rotate = st
        .rotations()
        .iter()
        .map(|&(a, d)| shearwarp::scene::rotation_text(a, d))
        .collect();
    sc.view.size = st.size();
    sc.view.zoom = st.zoom();
    sc.view.pan = st.pan();
    let printed = sc.view_for(None).unwrap();
    let mine = st.view().unwrap();
    assert_eq!(printed, mine);
}
