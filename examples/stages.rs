//! Repeats one stage of a frame of the built-in demo (VolPack's example scene on brainsmall),
//! for profiling a stage by itself:
//!
//! ```sh
//! cargo build --release --example stages
//! RAYON_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file=/dev/null \
//!     target/release/examples/stages composite 11    # and again with 1: the difference / 10
//! target/release/examples/stages render 500          # wall-clock median and minimum
//! ```
//!
//! Stages: `shade` (the per-view shading table), `composite`, `warp`, `render` (all of a frame;
//! the warp and the frame into 8-bit grey pixels, as the CLI renders the scene's grey PNG).
//! `PERCENTILES=1` also prints the spread of the times; `SW_VOLUME=PATH,NX,NY,NZ,SIZE` renders
//! a raw u8 volume (e.g. `scripts/volpack-compare.sh`'s `brain-x2.raw,256,256,168,512`) with
//! the same scene instead of brainsmall.

use std::process::ExitCode;
use std::time::Instant;

use shearwarp::composite::{composite, CompositeParams};
use shearwarp::{Renderer, Scene};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let (Some(stage), Some(Ok(n))) = (args.get(1), args.get(2).map(|n| n.parse::<usize>())) else {
        eprintln!("usage: stages shade|composite|warp|render N");
        return ExitCode::from(2);
    };
    if !["shade", "composite", "warp", "render"].contains(&stage.as_str()) {
        eprintln!("unknown stage '{stage}' (shade, composite, warp, render)");
        return ExitCode::from(2);
    }
    // As the CLI does: the main thread is one of the pool's workers.
    let _ = rayon::ThreadPoolBuilder::new()
        .use_current_thread()
        .build_global();
    let run = || -> shearwarp::Result<Vec<f64>> {
        let mut sc = Scene::demo();
        // SW_VOLUME=PATH,NX,NY,NZ,SIZE: a raw u8 volume instead of the demo's (profiling aid).
        if let Ok(v) = std::env::var("SW_VOLUME") {
            let p: Vec<&str> = v.split(',').collect();
            let n = |i: usize| p[i].parse::<usize>().expect("SW_VOLUME=PATH,NX,NY,NZ,SIZE");
            sc.volume.path = Some(p[0].into());
            sc.volume.dims = Some([n(1), n(2), n(3)]);
            sc.volume.sample_type = Some(shearwarp::SampleType::U8);
            sc.view.size = [n(4), n(4)];
        }
        let vol = sc.load_volume()?;
        let tf = sc.transfer_function(vol.sample_type(), 0.0, 255.0)?;
        let mut r = Renderer::new(&vol, &tf, sc.classify_options()?)?;
        // As the CLI renders a stream of frames.
        r.set_thread_spin(shearwarp::render::warm::SPIN);
        let s = sc.settings()?;
        let v = sc.view()?;
        let f = r.factorize(&v)?;
        r.prepare(std::slice::from_ref(&v), &s)?;
        let table = r.classified().view_table(s.mode, f.sample_ratio);
        let shade = r.shade_table(&f, &s)?;
        let p = CompositeParams {
            mode: s.mode,
            interp: s.interp,
            table: &table,
            shade: shade.as_ref(),
            depth_cue: s.depth_cue,
            max_opacity: s.max_opacity,
            slice_samples: 1,
            clip: None,
            cancel: None,
        };
        let inter = composite(r.classified(), r.encodings(), &f, &p);
        let mut times = Vec::with_capacity(n);
        for _ in 0..n {
            let t = Instant::now();
            match stage.as_str() {
                "shade" => drop(std::hint::black_box(r.shade_table(&f, &s)?)),
                "composite" => drop(std::hint::black_box(composite(
                    r.classified(),
                    r.encodings(),
                    &f,
                    &p,
                ))),
                // Into 8-bit grey, as the CLI renders the demo's grey PNG.
                "warp" => drop(std::hint::black_box(shearwarp::warp::warp_as::<u8>(
                    &inter,
                    &f.warp,
                    v.width(),
                    v.height(),
                    s.background,
                ))),
                _ => drop(std::hint::black_box(r.render_as::<u8>(&v, &s)?)),
            }
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        Ok(times)
    };
    match run() {
        Ok(mut times) => {
            times.sort_by(f64::total_cmp);
            if let (Some(min), Some(med)) = (times.first(), times.get(times.len() / 2)) {
                println!("{stage}: {n} runs, median {med:.3} ms, min {min:.3} ms");
                if std::env::var_os("PERCENTILES").is_some() {
                    let q: Vec<String> = [5, 10, 25, 50, 75, 90, 95]
                        .iter()
                        .map(|p| format!("p{p} {:.3}", times[times.len() * p / 100]))
                        .collect();
                    println!("  {}", q.join(", "));
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("stages: {e}");
            ExitCode::FAILURE
        }
    }
}
