//! Benchmarks: shear-warp against the ray caster on VolPack's example scene, at the settings
//! the `compare` report shows.
//!
//! Volumes: the built-in demo, and `brainsmall.den` from `$SHEARWARP_BRAIN` or
//! `../shared/data/brainsmall.den` (skipped when neither exists).
//! Run with `cargo bench --bench render`.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use shearwarp::composite::Interp;
use shearwarp::{Precision, RayCastSettings, Renderer, Scene};

fn scene_renderer(scene: &Scene) -> Renderer {
    let vol = scene.load_volume().expect("volume");
    let st = vol.stats(1);
    let tf = scene
        .transfer_function(vol.sample_type(), st.min, st.max)
        .expect("tf");
    Renderer::new(&vol, &tf, scene.classify_options().expect("opts")).expect("classify")
}

fn bench_scene(c: &mut Criterion, name: &str, mut scene: Scene) {
    let mut g = c.benchmark_group(name);
    for size in [256usize, 512] {
        scene.view.size = [size, size];
        let r = scene_renderer(&scene);
        let view = scene.view().expect("view");
        let s = scene.settings().expect("settings");
        g.bench_function(format!("shear-warp bilinear {size}"), |b| {
            b.iter(|| r.render(&view, &s).expect("render"))
        });
        let rc = RayCastSettings {
            interp: Interp::Bilinear,
            step: 1.0,
            early_termination: true,
            precision: Precision::F32,
        };
        g.bench_function(format!("raycast trilinear step 1 {size}"), |b| {
            b.iter(|| r.raycast(&view, &s, &rc).expect("raycast"))
        });
    }
    g.finish();
}

fn bench(c: &mut Criterion) {
    bench_scene(c, "demo", Scene::demo());
    let brain = std::env::var_os("SHEARWARP_BRAIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../shared/data/brainsmall.den"
            ))
        });
    if brain.exists() {
        let mut s = Scene::demo();
        s.volume.path = Some(brain);
        bench_scene(c, "brainsmall.den", s);
    } else {
        eprintln!("brainsmall.den not found (set SHEARWARP_BRAIN); skipping");
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
