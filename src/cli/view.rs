//! `shearwarp view`: a window to turn a volume in. The window is a thin layer over
//! [`shearwarp::viewer::ViewState`]: it feeds it the mouse and keys, and a render thread
//! renders the frames the state asks for (classic while the view moves, refined once it
//! rests), abandoning a refinement as soon as a newer view is posted. The window's thread
//! never renders, so input is never held up by a frame.

use std::num::NonZeroU32;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use clap::Args;
use winit::application::ApplicationHandler;
use winit::dpi::PhysicalSize;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop, EventLoopProxy};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

use shearwarp::scene::TransferSpec;
use shearwarp::viewer::{self, Action, Button, Modifiers, Quality, Start, ViewState, QUALITIES};
use shearwarp::{
    save_image, Bits, Error, Image, Mode, RenderSettings, Renderer, Result, Scene,
    TransferFunction, Volume,
};

use super::command::{name, render_args, shell_line};
use super::render::parse_size;
use super::scene_args::SceneArgs;

/// The options of `view`.
#[derive(Args)]
#[command(after_help = format!("Mouse and keys in the window:\n{}", viewer::bindings_help()))]
pub(super) struct ViewArgs {
    #[command(flatten)]
    pub(super) scene: SceneArgs,
    /// Folder the `s` key saves into (shearwarp-view-001.png, the next free number; nothing
    /// is overwritten).
    #[arg(long, default_value = ".", value_name = "DIR")]
    pub(super) save_dir: PathBuf,
    /// Memory limit for the volume and one frame's buffers (as for `render`).
    #[arg(long, default_value = "auto", value_name = "SIZE")]
    pub(super) max_memory: String,
    /// Print a line per frame shown (its stage, render and presentation times, the time from
    /// the input to the screen, its rotations, and whether the view moved or rests) and, at
    /// quit, the frame rate while the view moved: for scripts that measure the viewer.
    #[arg(long)]
    pub(super) stats: bool,
}

/// The window's size when the scene sets none.
const DEFAULT_SIZE: usize = 512;
/// How long the view must stay still after a wheel turn before it is refined.
const REST_AFTER: Duration = Duration::from_millis(150);

/// What the render thread sends the window.
enum Event {
    /// A finished frame.
    Frame(Frame),
    /// A view saved (the path) or printed (the command).
    Saved(PathBuf),
    /// A render failed: shown in the title, the last frame kept.
    Failed(String),
}

/// A rendered frame, as the window's pixels (0RGB).
struct Frame {
    pixels: Vec<WindowPx>,
    size: [usize; 2],
    quality: Quality,
    mode: Mode,
    ms: f64,
    /// The last stage of its schedule: the view is at rest and fully refined.
    last: bool,
    /// The view moved when it was asked for (a drag or a wheel turn).
    moving: bool,
    /// Its rotations, as `--rotate` takes them (for `--stats`).
    rotate: String,
    /// When the view it shows was asked for (the input that moved it).
    asked: Instant,
}

/// A frame asked of the render thread.
struct Job {
    state: ViewState,
    stages: Vec<Quality>,
    moving: bool,
    /// Save the rest quality to this file instead of showing frames.
    save: Option<PathBuf>,
    /// When it was posted.
    asked: Instant,
}

/// The render thread's mailbox: the saves asked for, in order, and the newest view (one not
/// yet started is replaced by a newer one), and the flag that abandons a refinement under
/// way.
struct Mailbox {
    jobs: Mutex<Pending>,
    ready: Condvar,
    cancel: AtomicBool,
    quit: AtomicBool,
}

#[derive(Default)]
struct Pending {
    saves: std::collections::VecDeque<Job>,
    view: Option<Job>,
}

impl Mailbox {
    fn post(&self, job: Job) {
        let mut j = self.jobs.lock().expect("mailbox");
        if job.save.is_some() {
            j.saves.push_back(job);
        } else {
            j.view = Some(job);
        }
        self.cancel.store(true, Ordering::Relaxed);
        self.ready.notify_one();
    }
}

/// What the viewer renders from: the volume, its scene and its value range.
struct Model {
    vol: Volume,
    scene: Scene,
    range: (f64, f64),
    max_memory: u64,
    /// The last base transfer function ([`Model::base_transfer`]).
    base: Mutex<Option<BaseTransfer>>,
}

/// A base transfer function, with the preset and mode it is for.
type BaseTransfer = (
    (Option<shearwarp::Preset>, Mode),
    TransferSpec,
    TransferFunction,
);

impl Model {
    /// The scene of `st`: the start scene with the view, mode, sampling and transfer
    /// function the viewer has changed, as `p` prints it and `s` renders it.
    fn scene_of(&self, st: &ViewState) -> Result<Scene> {
        let mut sc = self.view_scene_of(st);
        sc.transfer = self.transfer_of(st)?.0;
        Ok(sc)
    }

    /// [`Model::scene_of`] but for the transfer function (the start scene's).
    fn view_scene_of(&self, st: &ViewState) -> Scene {
        let mut sc = self.scene.clone();
        let v = &mut sc.view;
        v.rotate = st
            .rotations()
            .into_iter()
            .map(|(ax, deg)| shearwarp::scene::rotation_text(ax, deg))
            .collect();
        v.size = st.size();
        v.zoom = st.zoom();
        v.pan = st.pan();
        v.frames = 1;
        let r = &mut sc.render;
        let rest = st.sampling(st.rest);
        r.mode = st.mode;
        r.interp = st.interp;
        r.supersample = rest.supersample;
        r.slice_samples = rest.slice_samples;
        if !st.composite_bilinear() {
            r.preintegrated = false;
            r.sample_normals = false;
            r.shadows = false;
            r.shadow_light = 0;
            r.shadow_bias = shearwarp::Shadows::default().bias;
        }
        sc
    }

    /// The transfer function of `st`: the scene's, or the preset chosen, moved by the window
    /// and level (as points, so that a printed command says it). Costs a pass over the volume
    /// (its value range) where the scene's transfer function is relative to it.
    fn transfer_of(&self, st: &ViewState) -> Result<(TransferSpec, TransferFunction)> {
        let (spec, base) = self.base_transfer(st)?;
        if st.window_level.is_identity() {
            return Ok((spec, base));
        }
        let tf = st.window_level.apply(&base, self.range.0, self.range.1)?;
        let mut t = spec;
        // The moved points replace the base's wholesale (whatever preset is named then only
        // lends its gradient ramp and minimum, which presets leave unset).
        t.preset = Some(t.preset.unwrap_or(shearwarp::Preset::Mr));
        t.opacity = Some(tf.opacity_points().iter().map(|p| [p.0, p.1]).collect());
        t.color = Some(
            tf.color_points()
                .iter()
                .map(|p| [p.0, p.1[0], p.1[1], p.1[2]])
                .collect(),
        );
        t.window = None;
        Ok((t, tf))
    }

    /// The transfer function before the window and level: the scene's, or the preset
    /// chosen, for the mode. Kept for the last preset and mode (from the start, the scene's),
    /// so that a frame costs no pass over the volume, and a window-and-level drag one
    /// classification per frame.
    fn base_transfer(&self, st: &ViewState) -> Result<(TransferSpec, TransferFunction)> {
        let key = (st.preset, st.mode);
        let mut cache = self.base.lock().expect("transfer cache");
        if let Some((k, spec, tf)) = cache.as_ref() {
            if *k == key {
                return Ok((spec.clone(), tf.clone()));
            }
        }
        let mut sc = self.scene.clone();
        sc.render.mode = st.mode;
        if let Some(p) = st.preset {
            let t = &mut sc.transfer;
            t.preset = Some(p);
            t.opacity = None;
            t.color = None;
            t.window = None;
        }
        let tf = sc.transfer_for(&self.vol)?;
        *cache = Some((key, sc.transfer.clone(), tf.clone()));
        Ok((sc.transfer, tf))
    }

    fn settings_of(&self, sc: &Scene) -> Result<RenderSettings> {
        let mut s = sc.settings()?;
        s.max_memory = self.max_memory;
        Ok(s)
    }
}

/// Runs `view`.
pub(super) fn view(a: ViewArgs) -> Result<()> {
    let mut sc = a.scene.scene()?;
    if a.scene.size.is_none() && sc.view.size == shearwarp::scene::ViewSpec::default().size {
        sc.view.size = [DEFAULT_SIZE; 2];
    }
    if sc.view.frames > 1 {
        return Err(Error::invalid(
            "view shows one view: drop --frames (turn the volume by hand instead)",
        ));
    }
    if sc.view.perspective.is_some() {
        // (Its refinement schedule samples between slices, which perspective views lack.)
        return Err(Error::invalid(
            "view shows orthographic views only: drop --perspective (render and compare take it)",
        ));
    }
    let max_memory = parse_size(&a.max_memory)?;
    // Every option checked before the window and the volume.
    sc.settings()?.validate_shear_warp()?;
    sc.view()?;
    sc.classify_options()?;
    if !a.save_dir.is_dir() {
        return Err(Error::invalid(format!(
            "--save-dir {} is not a folder",
            a.save_dir.display()
        )));
    }
    // The display before the volume: a missing one is said at once.
    let event_loop = EventLoop::<Event>::with_user_event()
        .build()
        .map_err(|e| {
            // winit's text starts with where in its source it failed: left out.
            let e = e.to_string();
            let why = e.split_once(".rs:").map_or(&e[..], |(_, r)| {
                r.split_once(": ").map_or(r, |(_, why)| why)
            });
            Error::invalid(format!(
                "no display to open a window on ({}); set DISPLAY or WAYLAND_DISPLAY, or use `shearwarp render`",
                why.trim_end_matches(['.', ')'])
            ))
        })?;

    let vol = sc.load_volume_within(Some(max_memory))?;
    let view0 = sc.view_for(vol.direction())?;
    let tf = sc.transfer_for(&vol)?;
    let opts = shearwarp::ClassifyOptions {
        max_memory: Some(max_memory),
        ..sc.classify_options()?
    };
    let mut renderer = Renderer::new(&vol, &tf, opts)?;
    renderer.set_thread_spin(shearwarp::render::warm::SPIN);
    let stats = vol.stats(0);
    let start = Start {
        anatomical: match sc.view.anatomical {
            Some(s) => s.rotation(vol.direction()),
            None => glam::DMat3::IDENTITY,
        },
        rotate: sc
            .view
            .rotate
            .iter()
            .map(|r| shearwarp::scene::parse_rotation(r))
            .collect::<Result<_>>()?,
        zoom: sc.view.zoom,
        pan: sc.view.pan,
        mode: sc.render.mode,
        interp: sc.render.interp,
        rest: if sc.render.supersample > 1 || sc.render.slice_samples > 1 {
            Quality {
                supersample: sc.render.supersample,
                slice_samples: sc.render.slice_samples,
            }
        } else {
            QUALITIES[1]
        },
    };
    let state = ViewState::new(start, [view0.width(), view0.height()]);
    let (start_mode, start_transfer) = (sc.render.mode, sc.transfer.clone());
    let model = Arc::new(Model {
        vol,
        scene: sc,
        range: (stats.min, stats.max),
        max_memory,
        base: Mutex::new(Some(((None, start_mode), start_transfer, tf.clone()))),
    });
    let mailbox = Arc::new(Mailbox {
        jobs: Mutex::new(Pending::default()),
        ready: Condvar::new(),
        cancel: AtomicBool::new(false),
        quit: AtomicBool::new(false),
    });
    let proxy = event_loop.create_proxy();
    let worker = {
        let (m, mb) = (model.clone(), mailbox.clone());
        std::thread::spawn(move || {
            // The main thread, a worker of the global pool (see main.rs), runs the window
            // and never takes rayon's work: the render thread joins a pool of its own as its
            // first worker instead, so that every parallel stage starts on it at once.
            match rayon::ThreadPoolBuilder::new().use_current_thread().build() {
                Ok(pool) => pool.install(|| render_loop(&m, renderer, tf, &mb, &proxy)),
                Err(_) => render_loop(&m, renderer, tf, &mb, &proxy),
            }
        })
    };
    let mut app = App {
        state,
        model,
        mailbox: mailbox.clone(),
        save_dir: a.save_dir,
        stats: a.stats,
        window: None,
        surface: None,
        frame: None,
        note: String::new(),
        mods: Modifiers::default(),
        cursor: [0.0; 2],
        rest_at: None,
        moving: Moving::default(),
        error: None,
    };
    let run = event_loop.run_app(&mut app);
    mailbox.quit.store(true, Ordering::Relaxed);
    mailbox.cancel.store(true, Ordering::Relaxed);
    mailbox.ready.notify_one();
    let _ = worker.join();
    run.map_err(|e| Error::invalid(format!("the window failed: {e}")))?;
    if app.stats {
        app.moving.report()?;
    }
    match app.error {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// The render thread: takes the newest job, renders its stages (a refinement stops when a
/// newer job is posted) and sends each frame to the window.
fn render_loop(
    m: &Model,
    mut renderer: Renderer,
    tf: TransferFunction,
    mb: &Mailbox,
    proxy: &EventLoopProxy<Event>,
) {
    let mut tf = tf;
    loop {
        let job = {
            let mut j = mb.jobs.lock().expect("mailbox");
            loop {
                if mb.quit.load(Ordering::Relaxed) {
                    return;
                }
                if let Some(job) = j.saves.pop_front().or_else(|| j.view.take()) {
                    // Under the lock: a job posted after this one sets it again.
                    mb.cancel.store(false, Ordering::Relaxed);
                    break job;
                }
                j = mb.ready.wait(j).expect("mailbox");
            }
        };
        let sent = match run_job(m, &mut renderer, &mut tf, mb, proxy, &job) {
            Ok(()) => Ok(()),
            Err(e) => proxy.send_event(Event::Failed(e.to_string())),
        };
        if sent.is_err() {
            return; // The window is gone.
        }
    }
}

fn run_job(
    m: &Model,
    renderer: &mut Renderer,
    tf: &mut TransferFunction,
    mb: &Mailbox,
    proxy: &EventLoopProxy<Event>,
    job: &Job,
) -> Result<()> {
    let st = &job.state;
    // A classification only when the transfer function changed.
    let (_, new_tf) = m.transfer_of(st)?;
    if new_tf != *tf {
        renderer.set_transfer_function(&new_tf)?;
        *tf = new_tf;
    }
    // (The transfer function plays no part in the settings.)
    let sc = m.view_scene_of(st);
    let view = st.view()?;
    let base = m.settings_of(&sc)?;
    if let Some(path) = &job.save {
        // As `shearwarp render` writes an 8-bit PNG.
        let s = st.settings(&base, st.rest);
        if sc.render.grey {
            save_image(&renderer.render_as::<u8>(&view, &s)?, path, Bits::Eight)?;
        } else {
            save_image(
                &renderer.render_as::<[u8; 4]>(&view, &s)?,
                path,
                Bits::Eight,
            )?;
        }
        let _ = proxy.send_event(Event::Saved(path.clone()));
        return Ok(());
    }
    for (i, &q) in job.stages.iter().enumerate() {
        if i > 0 && mb.cancel.load(Ordering::Relaxed) {
            break;
        }
        let s = st.settings(&base, q);
        let t = Instant::now();
        // The first stage is always finished (a drag's frames would otherwise never show);
        // refinements give way to a newer view. A grey scene is warped into grey pixels, as
        // `render` writes it (a quarter of the colour warp's work).
        let cancel = (i > 0).then_some(&mb.cancel);
        let frame = if sc.render.grey {
            render_pixels::<GreyPx>(renderer, &view, &s, cancel)?
        } else {
            render_pixels::<ColourPx>(renderer, &view, &s, cancel)?
        };
        let Some((pixels, size)) = frame else { break };
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let f = Frame {
            pixels,
            size,
            quality: q,
            mode: st.mode,
            ms,
            last: i + 1 == job.stages.len(),
            moving: job.moving,
            rotate: sc.view.rotate.join(" "),
            asked: job.asked,
        };
        if proxy.send_event(Event::Frame(f)).is_err() {
            return Ok(());
        }
    }
    Ok(())
}

/// A window pixel, 0RGB, made by the warp itself (in parallel, with no pass of its own).
#[derive(Clone, Copy)]
struct WindowPx(u32);

fn xrgb([r, g, b]: [u8; 3]) -> WindowPx {
    WindowPx((r as u32) << 16 | (g as u32) << 8 | b as u32)
}

/// The pixel an 8-bit grey PNG stores, as a window pixel.
#[derive(Clone, Copy)]
struct GreyPx(WindowPx);

impl shearwarp::FinalPixel for GreyPx {
    #[inline(always)]
    fn from_rgba(p: [f32; 4]) -> Self {
        let g = <u8 as shearwarp::FinalPixel>::from_rgba(p);
        GreyPx(xrgb([g; 3]))
    }
}

/// The colour an 8-bit RGBA PNG stores (straight), as a window pixel.
#[derive(Clone, Copy)]
struct ColourPx(WindowPx);

impl shearwarp::FinalPixel for ColourPx {
    #[inline(always)]
    fn from_rgba(p: [f32; 4]) -> Self {
        let [r, g, b, _] = <[u8; 4] as shearwarp::FinalPixel>::from_rgba(p);
        ColourPx(xrgb([r, g, b]))
    }
}

impl From<GreyPx> for WindowPx {
    fn from(p: GreyPx) -> Self {
        p.0
    }
}

impl From<ColourPx> for WindowPx {
    fn from(p: ColourPx) -> Self {
        p.0
    }
}

/// Renders a frame in window pixels; `None` when `cancel` was set before it was done.
fn render_pixels<P: shearwarp::FinalPixel + Into<WindowPx>>(
    r: &Renderer,
    view: &shearwarp::View,
    s: &RenderSettings,
    cancel: Option<&AtomicBool>,
) -> Result<Option<(Vec<WindowPx>, [usize; 2])>> {
    let img: Option<Image<P>> = match cancel {
        None => Some(r.render_as(view, s)?),
        Some(c) => r.render_cancellable(view, s, c)?,
    };
    // (A move of the same bytes, which the compiler makes a no-op or a copy.)
    Ok(img.map(|i| {
        (
            i.data.into_iter().map(Into::into).collect(),
            [i.width, i.height],
        )
    }))
}

/// Frames shown while the view moved, for `--stats`.
#[derive(Default)]
struct Moving {
    shown: Vec<Instant>,
    render_ms: Vec<f64>,
    present_ms: Vec<f64>,
    /// From the input that asked for a frame to the frame on the screen.
    latency_ms: Vec<f64>,
}

impl Moving {
    fn report(&self) -> Result<()> {
        let med = |v: &[f64]| {
            let mut v = v.to_vec();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        // Frame rate over the gaps between frames shown while moving, the gaps over 250 ms
        // (pauses in the input) left out.
        let gaps: Vec<f64> = self
            .shown
            .windows(2)
            .map(|w| (w[1] - w[0]).as_secs_f64())
            .filter(|g| *g < 0.25)
            .collect();
        let fps = if gaps.is_empty() {
            f64::NAN
        } else {
            gaps.len() as f64 / gaps.iter().sum::<f64>()
        };
        let max = self.latency_ms.iter().copied().fold(f64::NAN, f64::max);
        out!(
            "moving_frames {} fps {:.1} render_ms_median {:.3} present_ms_median {:.3} latency_ms_median {:.3} latency_ms_max {:.3}",
            self.shown.len(),
            fps,
            med(&self.render_ms),
            med(&self.present_ms),
            med(&self.latency_ms),
            max
        );
        Ok(())
    }
}

struct App {
    state: ViewState,
    model: Arc<Model>,
    mailbox: Arc<Mailbox>,
    save_dir: PathBuf,
    stats: bool,
    window: Option<Rc<Window>>,
    surface: Option<softbuffer::Surface<Rc<Window>, Rc<Window>>>,
    frame: Option<Frame>,
    /// A message for the title (a failure, a saved file).
    note: String,
    mods: Modifiers,
    cursor: [f64; 2],
    /// When the view, still since a wheel turn, is to be refined.
    rest_at: Option<Instant>,
    moving: Moving,
    error: Option<Error>,
}

impl App {
    /// Asks for the current view: classic alone while it moves, else the whole schedule.
    fn post(&mut self, moving: bool) {
        let stages = if moving {
            vec![Quality::CLASSIC]
        } else {
            self.state.schedule()
        };
        self.mailbox.post(Job {
            state: self.state.clone(),
            stages,
            moving,
            save: None,
            asked: Instant::now(),
        });
    }

    fn act(&mut self, el: &ActiveEventLoop, a: Action) {
        match a {
            Action::Changed => {
                let moving = self.state.dragging();
                self.post(moving);
            }
            Action::Save => match next_free(&self.save_dir) {
                Ok(path) => self.mailbox.post(Job {
                    state: self.state.clone(),
                    stages: Vec::new(),
                    moving: false,
                    save: Some(path),
                    asked: Instant::now(),
                }),
                Err(e) => self.note = e.to_string(),
            },
            Action::Print => match self.model.scene_of(&self.state) {
                Ok(sc) => {
                    let (args, lost) = render_args(&sc);
                    let line = shell_line(
                        &["shearwarp".to_string(), "render".to_string()]
                            .into_iter()
                            .chain(args)
                            .collect::<Vec<_>>(),
                    );
                    println!("{line}");
                    for l in lost {
                        eprintln!("shearwarp: note: the command leaves out {l}");
                    }
                }
                Err(e) => self.note = e.to_string(),
            },
            Action::Help => print!("{}", viewer::bindings_help()),
            Action::Quit => el.exit(),
        }
        use std::io::Write as _;
        let _ = std::io::stdout().flush();
    }

    fn title(&self) -> String {
        let mut t = String::from("shearwarp view");
        if let Some(f) = &self.frame {
            t += &format!(" — {} {} {:.1} ms", name(&f.mode), f.quality.name(), f.ms);
            if !f.last && !f.moving {
                t += " (refining)";
            }
        }
        if !self.note.is_empty() {
            t += " — ";
            t += &self.note;
        }
        t
    }

    fn present(&mut self) {
        let (Some(w), Some(surface), Some(f)) = (&self.window, &mut self.surface, &self.frame)
        else {
            return;
        };
        let t = Instant::now();
        let size = w.inner_size();
        let (Some(sw), Some(sh)) = (NonZeroU32::new(size.width), NonZeroU32::new(size.height))
        else {
            return;
        };
        if surface.resize(sw, sh).is_err() {
            return;
        }
        let Ok(mut buf) = surface.buffer_mut() else {
            return;
        };
        let (bw, bh) = (size.width as usize, size.height as usize);
        let [fw, fh] = f.size;
        let copy = |d: &mut [u32], s: &[WindowPx]| d.iter_mut().zip(s).for_each(|(d, s)| *d = s.0);
        if [bw, bh] == f.size {
            copy(&mut buf, &f.pixels);
        } else {
            // A resize in flight: what overlaps, black around it.
            for y in 0..bh {
                let row = &mut buf[y * bw..(y + 1) * bw];
                if y < fh {
                    let n = bw.min(fw);
                    copy(&mut row[..n], &f.pixels[y * fw..y * fw + n]);
                    row[n..].fill(0);
                } else {
                    row.fill(0);
                }
            }
        }
        let _ = buf.present();
        let latency = f.asked.elapsed().as_secs_f64() * 1e3;
        if f.moving {
            self.moving.latency_ms.push(latency);
            self.moving.shown.push(Instant::now());
            self.moving.render_ms.push(f.ms);
            self.moving.present_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        if self.stats {
            println!(
                "frame {} {} render_ms {:.3} present_ms {:.3} latency_ms {:.3} rotate {} size {}x{}{}",
                name(&f.mode),
                f.quality.name(),
                f.ms,
                t.elapsed().as_secs_f64() * 1e3,
                latency,
                f.rotate,
                fw,
                fh,
                match (f.moving, f.last) {
                    (true, _) => " moving",
                    (false, true) => " rest",
                    (false, false) => "",
                }
            );
        }
    }
}

/// The next file name `shearwarp-view-NNN.png` not taken in `dir`.
fn next_free(dir: &Path) -> Result<PathBuf> {
    (1..10_000)
        .map(|i| dir.join(format!("shearwarp-view-{i:03}.png")))
        .find(|p| !p.exists())
        .ok_or_else(|| Error::invalid(format!("{} holds 9999 saved views", dir.display())))
}

impl ApplicationHandler<Event> for App {
    fn resumed(&mut self, el: &ActiveEventLoop) {
        if self.window.is_some() {
            return;
        }
        let [w, h] = self.state.size();
        let attrs = Window::default_attributes()
            .with_title("shearwarp view")
            .with_inner_size(PhysicalSize::new(w as u32, h as u32));
        let made = el
            .create_window(attrs)
            .map_err(|e| e.to_string())
            .and_then(|w| {
                let w = Rc::new(w);
                let ctx = softbuffer::Context::new(w.clone()).map_err(|e| e.to_string())?;
                let s = softbuffer::Surface::new(&ctx, w.clone()).map_err(|e| e.to_string())?;
                Ok((w, s))
            });
        match made {
            Ok((w, s)) => {
                self.window = Some(w);
                self.surface = Some(s);
                self.post(false);
            }
            Err(e) => {
                self.error = Some(Error::invalid(format!("cannot open a window: {e}")));
                el.exit();
            }
        }
    }

    fn user_event(&mut self, _: &ActiveEventLoop, ev: Event) {
        match ev {
            Event::Frame(f) => {
                self.note.clear();
                self.frame = Some(f);
                self.present();
            }
            Event::Saved(p) => {
                println!("saved {}", p.display());
                use std::io::Write as _;
                let _ = std::io::stdout().flush();
                self.note = format!("saved {}", p.display());
            }
            Event::Failed(e) => {
                eprintln!("shearwarp: {e}");
                self.note = e;
            }
        }
        if let Some(w) = &self.window {
            w.set_title(&self.title());
        }
    }

    fn window_event(&mut self, el: &ActiveEventLoop, _: WindowId, ev: WindowEvent) {
        let action = match ev {
            WindowEvent::CloseRequested => {
                el.exit();
                None
            }
            WindowEvent::RedrawRequested => {
                self.present();
                None
            }
            WindowEvent::Resized(s) => self.state.resize(s.width as usize, s.height as usize),
            WindowEvent::ModifiersChanged(m) => {
                self.mods = Modifiers {
                    shift: m.state().shift_key(),
                    ctrl: m.state().control_key(),
                };
                None
            }
            WindowEvent::CursorMoved { position, .. } => {
                self.cursor = [position.x, position.y];
                self.state.motion(position.x, position.y)
            }
            WindowEvent::MouseInput { state, button, .. } => {
                let b = match button {
                    MouseButton::Left => Some(Button::Left),
                    MouseButton::Right => Some(Button::Right),
                    MouseButton::Middle => Some(Button::Middle),
                    _ => None,
                };
                match (state, b) {
                    (ElementState::Pressed, Some(b)) => {
                        self.state
                            .press(b, self.mods, self.cursor[0], self.cursor[1]);
                        None
                    }
                    (ElementState::Released, Some(_)) => self.state.release(),
                    _ => None,
                }
            }
            WindowEvent::MouseWheel { delta, .. } => {
                let steps = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y as f64,
                    MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                };
                let a = self.state.wheel(steps);
                if a.is_some() {
                    // Classic now; refined once the wheel rests.
                    self.post(true);
                    self.rest_at = Some(Instant::now() + REST_AFTER);
                    el.set_control_flow(ControlFlow::WaitUntil(Instant::now() + REST_AFTER));
                }
                None
            }
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed => {
                let key = match &event.logical_key {
                    Key::Character(c) => Some(c.to_lowercase()),
                    Key::Named(NamedKey::Escape) => Some("Escape".to_string()),
                    _ => None,
                };
                key.and_then(|k| self.state.key(&k))
            }
            _ => None,
        };
        if let Some(a) = action {
            self.act(el, a);
        }
    }

    fn about_to_wait(&mut self, el: &ActiveEventLoop) {
        if let Some(t) = self.rest_at {
            if Instant::now() >= t {
                self.rest_at = None;
                el.set_control_flow(ControlFlow::Wait);
                if !self.state.dragging() {
                    self.post(false);
                }
            } else {
                el.set_control_flow(ControlFlow::WaitUntil(t));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shearwarp::viewer::WindowLevel;
    use shearwarp::{Phantom, Preset, SampleType};

    fn model(vol: Volume, scene: Scene) -> Model {
        let st = vol.stats(0);
        Model {
            vol,
            scene,
            range: (st.min, st.max),
            max_memory: 1 << 30,
            base: Mutex::new(None),
        }
    }

    fn state(sc: &Scene) -> ViewState {
        let start = Start {
            anatomical: glam::DMat3::IDENTITY,
            rotate: vec![],
            zoom: 1.0,
            pan: [0.0; 2],
            mode: sc.render.mode,
            interp: sc.render.interp,
            rest: QUALITIES[1],
        };
        ViewState::new(start, [64, 64])
    }

    #[test]
    fn the_transfer_function_rendered_is_the_one_the_printed_scene_makes() {
        let ct = Phantom::SheppLogan.volume(24, SampleType::I16).unwrap();
        for m in [
            model(shearwarp::demo_volume().unwrap(), Scene::demo()),
            model(ct, Scene::default()),
        ] {
            for preset in [
                None,
                Some(Preset::Grey),
                Some(Preset::CtBone),
                Some(Preset::Mr),
            ] {
                for mode in [Mode::Composite, Mode::Mip] {
                    for wl in [
                        WindowLevel::default(),
                        WindowLevel {
                            shift: 12.5,
                            scale: 0.7,
                        },
                    ] {
                        let mut st = state(&m.scene);
                        st.preset = preset;
                        st.mode = mode;
                        st.window_level = wl;
                        let (spec, tf) = m.transfer_of(&st).unwrap();
                        let mut sc = m.scene_of(&st).unwrap();
                        assert_eq!(sc.transfer, spec);
                        sc.render.mode = mode;
                        assert_eq!(
                            sc.transfer_for(&m.vol).unwrap(),
                            tf,
                            "{preset:?} {mode:?} {wl:?}"
                        );
                        if !wl.is_identity() {
                            let (_, base) = m.base_transfer(&st).unwrap();
                            assert_ne!(tf, base, "the window and level moved it");
                        }
                    }
                }
            }
        }
    }
}
