//! Rendering benchmarks: the built-in demo (brainsmall.den) at 256² and 512².
//!
//! Run with `cargo bench`. Figures quoted in the README come from this bench or from
//! `shearwarp render --timing`, with the command printed beside them.

use criterion::{criterion_group, criterion_main, Criterion};
use shearwarp::{
    demo_volume, Axis, NanPolicy, Preset, RenderSettings, Renderer, TransferFunction, View,
};

fn bench(c: &mut Criterion) {
    let vol = demo_volume().expect("demo volume");
    let st = vol.stats(1);
    let tf = TransferFunction::preset(Preset::Mr, st.min, st.max);
    let r = Renderer::new(&vol, &tf, NanPolicy::Error).expect("classify");
    let mut g = c.benchmark_group("shear-warp demo");
    for size in [256usize, 512] {
        let view = View::builder()
            .rotate(Axis::Y, 130.0)
            .rotate(Axis::X, -15.0)
            .size(size, size)
            .build()
            .expect("view");
        let s = RenderSettings {
            max_opacity: 0.95,
            ..Default::default()
        };
        g.bench_function(format!("composite {size}"), |b| {
            b.iter(|| r.render(&view, &s).expect("render"))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
