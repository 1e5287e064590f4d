//! Benchmarks: shear-warp against the ray caster on VolPack's example scene, at the settings
//! the `compare` report shows.
//!
//! Volumes: the built-in demo, and `brainsmall.den` from `$SHEARWARP_BRAIN` or
//! `../shared/data/brainsmall.den` (skipped when neither exists).
//! Run with `cargo bench --bench render`.

use std::path::PathBuf;

#[cfg(feature = "volpack")]
#[path = "support/volpack_ffi.rs"]
mod volpack_ffi;

use criterion::{criterion_group, criterion_main, Criterion};
use shearwarp::Interp;
use shearwarp::{Precision, RayCastSettings, Renderer, Scene};

/// As the CLI does: the calling thread is one of the global pool's workers, so that a frame's
/// parallel stages start on it instead of waking a pool thread (first call only).
fn pool() {
    let _ = rayon::ThreadPoolBuilder::new()
        .use_current_thread()
        .build_global();
}

fn scene_renderer(scene: &Scene) -> Renderer {
    pool();
    scene.renderer().expect("classify").1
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
        // Supersampled 2× within slices and 2× along the ray: the report's setting that beats
        // the step-1 ray caster's error.
        let ss = shearwarp::RenderSettings {
            supersample: 2,
            slice_samples: 2,
            ..s.clone()
        };
        g.bench_function(format!("shear-warp bilinear ss2 z2 {size}"), |b| {
            b.iter(|| r.render(&view, &ss).expect("render"))
        });
        let rc = RayCastSettings {
            interp: Interp::Bilinear,
            step: 1.0,
            early_termination: true,
            precision: Precision::F32,
            preintegrated: false,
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

/// Reclassification for a new transfer function against classifying from scratch (VolPack's
/// example scene on brainsmall.den, shading on; the new function makes most blocks empty).
fn bench_reclassify(c: &mut Criterion) {
    let scene = Scene::demo();
    let vol = scene.load_volume().expect("volume");
    let opts = scene.classify_options().expect("opts");
    let tf = scene
        .transfer_function(vol.sample_type(), 0.0, 255.0)
        .expect("tf");
    let mut narrow = scene.clone();
    narrow.transfer.opacity = Some(vec![[0.0, 0.0], [90.0, 0.0], [120.0, 1.0]]);
    let tf2 = narrow
        .transfer_function(vol.sample_type(), 0.0, 255.0)
        .expect("tf");
    let mut g = c.benchmark_group("classification");
    g.bench_function("from scratch", |b| {
        b.iter(|| Renderer::new(&vol, &tf2, opts).expect("classify"))
    });
    let mut r = Renderer::new(&vol, &tf, opts).expect("classify");
    g.bench_function("reclassify", |b| {
        b.iter(|| r.set_transfer_function(&tf2).expect("reclassify"))
    });
    g.finish();
}

/// VolPack and shearwarp on the same volume and scene, in one group (feature `volpack`).
/// Volumes: brainsmall.den, and the 2x / 4x copies from `../shared/bench/volpack/run.sh` in
/// `$SHEARWARP_VOLPACK_DIR` (default /tmp/volpack-bench) when present.
#[cfg(feature = "volpack")]
fn bench_volpack(c: &mut Criterion) {
    pool();
    let dir = std::env::var_os("SHEARWARP_VOLPACK_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/tmp/volpack-bench"));
    let brain = shearwarp::demo_volume().expect("demo");
    let shearwarp::Samples::U8(x1) = brain.samples() else {
        unreachable!()
    };
    let mut cases = vec![("x1 128x128x84 256", x1.clone(), [128, 128, 84], 256usize)];
    for (name, file, dims, size) in [
        (
            "x2 256x256x168 512",
            "brain-x2.raw",
            [256, 256, 168],
            512usize,
        ),
        (
            "x4 512x512x336 1024",
            "brain-x4.raw",
            [512, 512, 336],
            1024usize,
        ),
    ] {
        if let Ok(d) = std::fs::read(dir.join(file)) {
            cases.push((name, d.into(), dims, size));
        }
    }
    let mut g = c.benchmark_group("volpack vs shearwarp");
    for (name, data, dims, size) in cases {
        let mut vp = volpack_ffi::VolPack::new(&data, dims, size);
        g.bench_function(format!("volpack {name}"), |b| {
            b.iter(|| vp.frame(5.0).len())
        });
        let vol =
            shearwarp::Volume::new(dims, [1.0; 3], shearwarp::Samples::U8(data)).expect("volume");
        let mut scene = Scene::demo();
        scene.view.size = [size, size];
        let st = vol.stats(1);
        let tf = scene
            .transfer_function(vol.sample_type(), st.min, st.max)
            .expect("tf");
        let mut r =
            Renderer::new(&vol, &tf, scene.classify_options().expect("opts")).expect("classify");
        // As the CLI renders a stream of frames.
        r.set_thread_spin(shearwarp::render::warm::SPIN);
        let s = scene.settings().expect("settings");
        let v0 = scene.view().expect("view");
        let views: Vec<_> = (0..72)
            .map(|i| v0.rotated(shearwarp::Axis::Y, 5.0 * i as f64))
            .collect();
        r.prepare(&views, &s).expect("prepare");
        let mut i = 0;
        g.bench_function(format!("shearwarp {name}"), |b| {
            b.iter(|| {
                i = (i + 1) % views.len();
                // 8-bit grey, as VolPack's frames are.
                r.render_as::<u8>(&views[i], &s).expect("render")
            })
        });
    }
    g.finish();
}

#[cfg(not(feature = "volpack"))]
fn bench_volpack(_: &mut Criterion) {}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench, bench_reclassify, bench_volpack
}
criterion_main!(benches);
