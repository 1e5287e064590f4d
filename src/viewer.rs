//! The state of an interactive view, without a window: an arcball rotation, zoom and pan,
//! the mode, interpolation and quality schedule, the transfer function's window and level,
//! and what each key does. `shearwarp view` is a thin layer that feeds it mouse and key
//! events and renders the frames it asks for; everything here is tested without a display.
//!
//! The rotation is kept as one rotation after the scene's anatomical one and handed out as
//! three turns about x, y and z ([`ViewState::rotations`]; the scene's own list until the
//! first turn), and the view is built from those numbers ([`ViewState::view`]) exactly as a
//! scene's `rotate` list is: so the view on the screen is the one a `shearwarp render
//! --rotate x:A --rotate y:B --rotate z:C` command renders, to the bit, when the angles are
//! printed in full (Rust's `{}` prints the shortest text that reads back as the same number).

use glam::{DMat3, DQuat, DVec3};

use crate::classify::Mode;
use crate::error::Result;
use crate::factor::{Axis, View};
use crate::settings::{Interp, RenderSettings};
use crate::transfer::{Preset, TransferFunction};

/// Samples within and between slices for one stage of the quality schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Quality {
    /// Intermediate-image samples per voxel along each slice axis.
    pub supersample: usize,
    /// Samples per slice spacing along the ray (composite mode).
    pub slice_samples: usize,
}

impl Quality {
    /// Classic shear-warp: one sample per voxel, one per slice.
    pub const CLASSIC: Quality = Quality {
        supersample: 1,
        slice_samples: 1,
    };

    /// Short name, as `compare` writes it: `ss1-z1`.
    pub fn name(self) -> String {
        format!("ss{}-z{}", self.supersample, self.slice_samples)
    }
}

/// The qualities a view at rest refines to, chosen by the keys `1` to `4`.
pub const QUALITIES: [Quality; 4] = [
    Quality::CLASSIC,
    Quality {
        supersample: 2,
        slice_samples: 2,
    },
    Quality {
        supersample: 3,
        slice_samples: 3,
    },
    Quality {
        supersample: 4,
        slice_samples: 4,
    },
];

/// The modes the `m` key cycles through, in order.
pub const MODES: [Mode; 4] = [Mode::Composite, Mode::Mip, Mode::Minip, Mode::Average];

/// The presets the `t` key cycles through, in order.
pub const PRESETS: [Preset; 3] = [Preset::Grey, Preset::CtBone, Preset::Mr];

/// A mouse button.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Button {
    /// The left (primary) button.
    Left,
    /// The right (secondary) button.
    Right,
    /// The middle button.
    Middle,
}

/// Modifier keys held during a press.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Modifiers {
    /// Shift.
    pub shift: bool,
    /// Control.
    pub ctrl: bool,
}

/// What a drag does, chosen by the button and modifiers it starts with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DragKind {
    /// Left drag: the arcball.
    Rotate,
    /// Right, middle or shift + left drag: moves the volume in the image.
    Pan,
    /// Control + left drag: the transfer function's window (horizontal) and level
    /// (vertical).
    WindowLevel,
}

/// What a key asks of the window, beyond the view changes [`ViewState::key`] makes itself.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// The view changed (the image is to be rendered again).
    Changed,
    /// Save the view as a PNG.
    Save,
    /// Print the equivalent `shearwarp render` command line.
    Print,
    /// List the keys.
    Help,
    /// Quit.
    Quit,
}

/// Every key and mouse binding, with what it does: what `h` prints and `--help` lists.
pub const BINDINGS: &[(&str, &str)] = &[
    ("left drag", "rotate (arcball)"),
    ("right drag, shift + left drag", "pan"),
    ("wheel", "zoom"),
    (
        "ctrl + left drag",
        "transfer function: window (left/right), level (up/down)",
    ),
    ("m", "mode: composite, MIP, MinIP, average"),
    ("i", "interpolation: bilinear or nearest"),
    (
        "1 2 3 4",
        "quality at rest: classic, ss2-z2, ss3-z3, ss4-z4 (classic while moving)",
    ),
    ("t", "transfer-function preset: grey, ct-bone, mr"),
    ("r", "reset the view"),
    ("s", "save the view as a PNG (the rest quality)"),
    ("p", "print the equivalent `shearwarp render` command"),
    ("h", "list these keys"),
    ("q, Esc", "quit"),
];

/// [`BINDINGS`] as lines of text.
pub fn bindings_help() -> String {
    let w = BINDINGS.iter().map(|b| b.0.len()).max().unwrap_or(0);
    BINDINGS
        .iter()
        .map(|(k, d)| format!("  {k:w$}  {d}\n"))
        .collect()
}

/// The transfer function's window and level, as a change of its value axis: a value `v`
/// of the original is shown at `centre + shift + (v − centre) · scale`, `centre` the middle
/// of the data's range. Identity: shift 0, scale 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindowLevel {
    /// Moves the transfer function along the value axis, in data units.
    pub shift: f64,
    /// Widens (above 1) or narrows (below 1) the transfer function about the centre.
    pub scale: f64,
}

impl Default for WindowLevel {
    fn default() -> Self {
        WindowLevel {
            shift: 0.0,
            scale: 1.0,
        }
    }
}

impl WindowLevel {
    /// Whether this changes nothing.
    pub fn is_identity(&self) -> bool {
        self.shift == 0.0 && self.scale == 1.0
    }

    /// Where value `v` of the original transfer function goes.
    pub fn map(&self, v: f64, centre: f64) -> f64 {
        centre + self.shift + (v - centre) * self.scale
    }

    /// `tf` with its opacity and colour points moved (the gradient ramp and minimum opacity
    /// are left as they are), about the centre of the data range `[lo, hi]`.
    pub fn apply(&self, tf: &TransferFunction, lo: f64, hi: f64) -> Result<TransferFunction> {
        let c = (lo + hi) / 2.0;
        let o = tf
            .opacity_points()
            .iter()
            .map(|&(v, a)| (self.map(v, c), a))
            .collect();
        let col = tf
            .color_points()
            .iter()
            .map(|&(v, rgb)| (self.map(v, c), rgb))
            .collect();
        tf.clone().with_opacity(o)?.with_color(col)
    }
}

/// Where an interactive view starts, and where `r` returns it.
#[derive(Clone, Debug, PartialEq)]
pub struct Start {
    /// The rotation before the viewer's own: an anatomical side of the patient, or the
    /// identity.
    pub anatomical: DMat3,
    /// The scene's rotations after it, `(axis, degrees)` as a scene's `rotate` list.
    pub rotate: Vec<(Axis, f64)>,
    /// Zoom.
    pub zoom: f64,
    /// Pan (see [`crate::ViewBuilder::pan`]).
    pub pan: [f64; 2],
    /// Mode.
    pub mode: Mode,
    /// Interpolation within slices.
    pub interp: Interp,
    /// The quality a view at rest refines to.
    pub rest: Quality,
}

/// The state of an interactive view.
#[derive(Clone, Debug)]
pub struct ViewState {
    start: Start,
    /// The rotation after the anatomical one (eye space: x right, y down, z into the screen).
    turn: DQuat,
    /// Whether the view was turned since the start (or the last reset).
    turned: bool,
    zoom: f64,
    pan: [f64; 2],
    size: [usize; 2],
    /// The mode.
    pub mode: Mode,
    /// The interpolation within slices.
    pub interp: Interp,
    /// The quality a view at rest refines to.
    pub rest: Quality,
    /// The transfer-function preset chosen with `t`, if any (else the scene's).
    pub preset: Option<Preset>,
    /// The window and level set by ctrl-drag.
    pub window_level: WindowLevel,
    drag: Option<Drag>,
    generation: u64,
}

#[derive(Clone, Copy, Debug)]
struct Drag {
    kind: DragKind,
    last: [f64; 2],
}

/// Zoom per wheel step.
const WHEEL_ZOOM: f64 = 1.1;
/// The zoom range the wheel keeps to.
const ZOOM_RANGE: (f64, f64) = (0.05, 50.0);
/// Pixels of horizontal drag that double the transfer function's window.
const WINDOW_DOUBLING_PIXELS: f64 = 200.0;

impl ViewState {
    /// A view at `start`, `size` pixels.
    pub fn new(start: Start, size: [usize; 2]) -> ViewState {
        let mut s = ViewState {
            turn: DQuat::IDENTITY,
            turned: false,
            zoom: start.zoom,
            pan: start.pan,
            size,
            mode: start.mode,
            interp: start.interp,
            rest: start.rest,
            preset: None,
            window_level: WindowLevel::default(),
            drag: None,
            generation: 0,
            start,
        };
        s.reset_view();
        s
    }

    fn reset_view(&mut self) {
        let m = self
            .start
            .rotate
            .iter()
            .fold(DMat3::IDENTITY, |m, &(ax, deg)| {
                crate::factor::rotation(ax, deg) * m
            });
        self.turn = DQuat::from_mat3(&m).normalize();
        self.turned = false;
        self.zoom = self.start.zoom;
        self.pan = self.start.pan;
    }

    /// Counts every change that alters the image: a renderer compares it with the frame's
    /// to know the frame is out of date.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    fn changed(&mut self) -> Action {
        self.generation += 1;
        Action::Changed
    }

    /// The image size.
    pub fn size(&self) -> [usize; 2] {
        self.size
    }

    /// The zoom.
    pub fn zoom(&self) -> f64 {
        self.zoom
    }

    /// The pan.
    pub fn pan(&self) -> [f64; 2] {
        self.pan
    }

    /// Whether a drag is under way (the view is moving).
    pub fn dragging(&self) -> bool {
        self.drag.is_some()
    }

    /// The rotation after the anatomical one, `(axis, degrees)` in the order a scene's
    /// `rotate` list applies them: the start's own list until the view is first turned (so
    /// that a printed command says what the scene said), then three turns about x, y and z.
    pub fn rotations(&self) -> Vec<(Axis, f64)> {
        if !self.turned {
            return self.start.rotate.clone();
        }
        let m = DMat3::from_quat(self.turn);
        // m = rotation(z, c) · rotation(y, b) · rotation(x, a), each `rotation(axis, d)` the
        // textbook rotation by −d: m = Rz(γ) Ry(β) Rx(α) with (α, β, γ) = −(a, b, c).
        let e = |r: usize, c: usize| m.col(c)[r];
        let cb = e(0, 0).hypot(e(1, 0));
        let beta = (-e(2, 0)).atan2(cb);
        let (alpha, gamma) = if cb > 1e-12 {
            (e(2, 1).atan2(e(2, 2)), e(1, 0).atan2(e(0, 0)))
        } else {
            // Gimbal lock (β = ±90°): only α − γ (or α + γ) is defined; all in α.
            let sb = beta.sin().signum();
            ((sb * e(0, 1)).atan2(e(1, 1)), 0.0)
        };
        let deg = |r: f64| {
            let d = -r.to_degrees();
            // No "-0" in a printed command.
            if d == 0.0 {
                0.0
            } else {
                d
            }
        };
        vec![
            (Axis::X, deg(alpha)),
            (Axis::Y, deg(beta)),
            (Axis::Z, deg(gamma)),
        ]
    }

    /// The view to render, built from [`ViewState::rotations`] as a scene builds its view.
    pub fn view(&self) -> Result<View> {
        let mut b = View::builder()
            .size(self.size[0], self.size[1])
            .zoom(self.zoom)
            .pan(self.pan)
            .rotation(self.start.anatomical);
        for (ax, deg) in self.rotations() {
            b = b.rotate(ax, deg);
        }
        b.build()
    }

    /// `base` with this view's mode, interpolation and sampling `q` (slices samples only in
    /// composite mode, which alone has them; pre-integration and shadows only there too).
    pub fn settings(&self, base: &RenderSettings, q: Quality) -> RenderSettings {
        let q = self.sampling(q);
        let mut s = base.clone();
        s.mode = self.mode;
        s.interp = self.interp;
        s.supersample = q.supersample;
        s.slice_samples = q.slice_samples;
        if !self.composite_bilinear() {
            s.preintegrated = false;
            s.sample_normals = false;
            s.shadows = None;
        }
        s
    }

    /// `q` as this view's mode takes it: samples between slices only in composite mode.
    pub fn sampling(&self, q: Quality) -> Quality {
        Quality {
            slice_samples: if self.mode == Mode::Composite {
                q.slice_samples
            } else {
                1
            },
            ..q
        }
    }

    /// Whether pre-integration and shadows apply: composite mode, bilinear.
    pub fn composite_bilinear(&self) -> bool {
        self.mode == Mode::Composite && self.interp == Interp::Bilinear
    }

    /// The stages a frame goes through: classic alone while the view moves; at rest, classic
    /// then each quality up to the rest one (a renderer abandons the rest of the list as soon
    /// as the generation moves on).
    pub fn schedule(&self) -> Vec<Quality> {
        if self.dragging() {
            return vec![Quality::CLASSIC];
        }
        let mut v = vec![Quality::CLASSIC];
        v.extend(
            QUALITIES
                .iter()
                .copied()
                .filter(|q| q.supersample > 1 && q.supersample <= self.rest.supersample),
        );
        if *v.last().expect("classic") != self.rest {
            v.push(self.rest);
        }
        v
    }

    /// Resizes the image (a window resized).
    pub fn resize(&mut self, width: usize, height: usize) -> Option<Action> {
        let s = [width.max(1), height.max(1)];
        (s != self.size).then(|| {
            self.size = s;
            self.changed()
        })
    }

    /// A button pressed at pixel `(x, y)` starts a drag.
    pub fn press(&mut self, button: Button, m: Modifiers, x: f64, y: f64) {
        let kind = match (button, m.ctrl, m.shift) {
            (Button::Left, true, _) => DragKind::WindowLevel,
            (Button::Left, false, false) => DragKind::Rotate,
            _ => DragKind::Pan,
        };
        self.drag = Some(Drag { kind, last: [x, y] });
    }

    /// The drag under way, if any.
    pub fn drag_kind(&self) -> Option<DragKind> {
        self.drag.map(|d| d.kind)
    }

    /// The pointer moved to `(x, y)`: the drag under way turns, pans or changes the
    /// transfer function. `Some(Changed)` when the image changes.
    pub fn motion(&mut self, x: f64, y: f64) -> Option<Action> {
        let d = self.drag.as_mut()?;
        let [x0, y0] = std::mem::replace(&mut d.last, [x, y]);
        if [x0, y0] == [x, y] {
            return None;
        }
        let kind = d.kind;
        let side = self.size[0].min(self.size[1]) as f64;
        match kind {
            DragKind::Rotate => {
                let q = arcball(self.size, [x0, y0], [x, y]);
                self.turn = (q * self.turn).normalize();
                self.turned = true;
            }
            DragKind::Pan => {
                self.pan[0] += (x - x0) / side;
                self.pan[1] += (y - y0) / side;
            }
            DragKind::WindowLevel => {
                let wl = &mut self.window_level;
                wl.scale *= ((x - x0) / WINDOW_DOUBLING_PIXELS).exp2();
                wl.scale = wl.scale.clamp(1e-3, 1e3);
                // Up raises the level: the transfer function moves to higher values by a
                // window's width per image height.
                wl.shift += (y0 - y) / self.size[1] as f64;
            }
        }
        Some(self.changed())
    }

    /// The button was released: the drag ends and the view comes to rest (`Changed`: the
    /// refinement is due).
    pub fn release(&mut self) -> Option<Action> {
        self.drag.take().map(|_| self.changed())
    }

    /// The wheel turned `steps` notches (positive: away from the user, zooming in).
    pub fn wheel(&mut self, steps: f64) -> Option<Action> {
        if !steps.is_finite() || steps == 0.0 {
            return None;
        }
        let z = (self.zoom * WHEEL_ZOOM.powf(steps)).clamp(ZOOM_RANGE.0, ZOOM_RANGE.1);
        (z != self.zoom).then(|| {
            self.zoom = z;
            self.changed()
        })
    }

    /// A key (its text: `"m"`, `"1"`, or `"Escape"`): the view changes it makes itself
    /// (`Changed`), what it asks of the window otherwise; `None` for a key bound to nothing.
    pub fn key(&mut self, key: &str) -> Option<Action> {
        match key {
            "m" => {
                let i = MODES.iter().position(|&m| m == self.mode).unwrap_or(0);
                self.mode = MODES[(i + 1) % MODES.len()];
                Some(self.changed())
            }
            "i" => {
                self.interp = match self.interp {
                    Interp::Bilinear => Interp::Nearest,
                    Interp::Nearest => Interp::Bilinear,
                };
                Some(self.changed())
            }
            "1" | "2" | "3" | "4" => {
                let q = QUALITIES[key.parse::<usize>().expect("a digit") - 1];
                (q != self.rest).then(|| {
                    self.rest = q;
                    self.changed()
                })
            }
            "t" => {
                let next = match self.preset {
                    None => PRESETS[0],
                    Some(p) => {
                        let i = PRESETS.iter().position(|&x| x == p).unwrap_or(0);
                        PRESETS[(i + 1) % PRESETS.len()]
                    }
                };
                self.preset = Some(next);
                self.window_level = WindowLevel::default();
                Some(self.changed())
            }
            "r" => {
                self.reset_view();
                self.mode = self.start.mode;
                self.interp = self.start.interp;
                self.window_level = WindowLevel::default();
                self.preset = None;
                self.drag = None;
                Some(self.changed())
            }
            "s" => Some(Action::Save),
            "p" => Some(Action::Print),
            "h" => Some(Action::Help),
            "q" | "Escape" => Some(Action::Quit),
            _ => None,
        }
    }
}

/// The point of the arcball under pixel `p`: the unit sphere whose silhouette is the circle
/// inscribed in the image, in eye space (its near half, toward the viewer, is −z); a pixel
/// outside the circle maps to its rim.
fn ball_point(size: [usize; 2], p: [f64; 2]) -> DVec3 {
    let r = size[0].min(size[1]).max(1) as f64 / 2.0;
    let x = (p[0] - size[0] as f64 / 2.0) / r;
    let y = (p[1] - size[1] as f64 / 2.0) / r;
    let d2 = x * x + y * y;
    if d2 <= 1.0 {
        DVec3::new(x, y, -(1.0 - d2).sqrt())
    } else {
        let d = d2.sqrt();
        DVec3::new(x / d, y / d, 0.0)
    }
}

/// The arcball's rotation for a drag from pixel `a` to pixel `b` (Shoemake): the one that
/// takes the ball's point under `a` to the point under `b`, in eye space. Rotations compose
/// without gimbal lock, and a drag across the ball's centre turns about the axis in the
/// image's plane at right angles to it.
pub fn arcball(size: [usize; 2], a: [f64; 2], b: [f64; 2]) -> DQuat {
    let (pa, pb) = (ball_point(size, a), ball_point(size, b));
    if (pa - pb).length_squared() < 1e-24 {
        return DQuat::IDENTITY;
    }
    DQuat::from_rotation_arc(pa, pb)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn start() -> Start {
        Start {
            anatomical: DMat3::IDENTITY,
            rotate: vec![(Axis::Y, 130.0), (Axis::X, -15.0)],
            zoom: 1.0,
            pan: [0.0; 2],
            mode: Mode::Composite,
            interp: Interp::Bilinear,
            rest: QUALITIES[1],
        }
    }

    fn total(s: &ViewState) -> DMat3 {
        s.view().unwrap().rotation()
    }

    #[test]
    fn the_three_turns_rebuild_the_rotation() {
        // From the scene's own list, through many random drags, and at gimbal lock.
        let s0 = ViewState::new(start(), [300, 200]);
        let want =
            crate::factor::rotation(Axis::X, -15.0) * crate::factor::rotation(Axis::Y, 130.0);
        assert!((total(&s0) - want)
            .abs()
            .to_cols_array()
            .iter()
            .all(|e| *e < 1e-12));
        let mut s = s0.clone();
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..2000 {
            let before = DMat3::from_quat(s.turn);
            s.press(
                Button::Left,
                Modifiers::default(),
                rnd() * 300.0,
                rnd() * 200.0,
            );
            s.motion(rnd() * 300.0, rnd() * 200.0);
            s.release();
            assert_ne!(before, DMat3::from_quat(s.turn));
            let err = (total(&s) - DMat3::from_quat(s.turn)).abs().to_cols_array();
            assert!(err.iter().all(|e| *e < 1e-9), "{err:?}");
        }
        for (a, b, c) in [(10.0, 90.0, 0.0), (0.0, -90.0, 30.0), (45.0, 90.0, -20.0)] {
            let m = crate::factor::rotation(Axis::Z, c)
                * crate::factor::rotation(Axis::Y, b)
                * crate::factor::rotation(Axis::X, a);
            s.turn = DQuat::from_mat3(&m);
            s.turned = true;
            let err = (total(&s) - m).abs().to_cols_array();
            assert!(
                err.iter().all(|e| *e < 1e-9),
                "gimbal lock {a} {b} {c}: {err:?}"
            );
        }
    }

    #[test]
    fn a_drag_right_turns_the_near_side_right_and_back_undoes_it() {
        let mut s = ViewState::new(
            Start {
                rotate: vec![],
                ..start()
            },
            [200, 200],
        );
        s.press(Button::Left, Modifiers::default(), 100.0, 100.0);
        s.motion(130.0, 100.0);
        // The volume point nearest the viewer (−z in eye space) moved toward +x.
        let near = total(&s) * DVec3::NEG_Z;
        assert!(near.x > 0.2 && near.y.abs() < 1e-12, "{near}");
        // The rotation is about the image's vertical axis: y stays.
        assert!((total(&s) * DVec3::Y - DVec3::Y).length() < 1e-12);
        s.motion(100.0, 100.0);
        assert!((total(&s) - DMat3::IDENTITY)
            .abs()
            .to_cols_array()
            .iter()
            .all(|e| *e < 1e-12));
        // A drag across the whole ball from rim to rim turns half a turn.
        s.release();
        s.press(Button::Left, Modifiers::default(), 0.0, 100.0);
        s.motion(200.0, 100.0);
        let near = total(&s) * DVec3::NEG_Z;
        assert!((near - DVec3::Z).length() < 1e-9, "{near}");
    }

    #[test]
    fn pan_zoom_and_window_level_drags() {
        let mut s = ViewState::new(start(), [400, 200]);
        let g = s.generation();
        s.press(Button::Right, Modifiers::default(), 10.0, 10.0);
        assert_eq!(s.drag_kind(), Some(DragKind::Pan));
        assert_eq!(s.motion(110.0, 60.0), Some(Action::Changed));
        assert_eq!(s.pan(), [0.5, 0.25]);
        assert_eq!(s.motion(110.0, 60.0), None, "no move, no change");
        assert_eq!(s.release(), Some(Action::Changed));
        s.press(
            Button::Left,
            Modifiers {
                shift: true,
                ctrl: false,
            },
            0.0,
            0.0,
        );
        assert_eq!(s.drag_kind(), Some(DragKind::Pan));
        s.release();
        assert!(s.generation() > g);
        assert_eq!(s.wheel(2.0), Some(Action::Changed));
        assert!((s.zoom() - 1.21).abs() < 1e-12);
        for _ in 0..200 {
            s.wheel(-1.0);
        }
        assert_eq!(s.zoom(), ZOOM_RANGE.0);
        assert_eq!(s.wheel(-1.0), None, "the zoom keeps to its range");
        assert_eq!(s.wheel(f64::NAN), None);
        s.press(
            Button::Left,
            Modifiers {
                shift: false,
                ctrl: true,
            },
            0.0,
            100.0,
        );
        assert_eq!(s.drag_kind(), Some(DragKind::WindowLevel));
        s.motion(200.0, 50.0);
        assert_eq!(s.window_level.scale, 2.0);
        assert_eq!(s.window_level.shift, 0.25);
        // The rotation did not move.
        assert_eq!(
            s.rotations(),
            ViewState::new(start(), [400, 200]).rotations()
        );
        s.key("r");
        assert_eq!((s.zoom(), s.pan()), (1.0, [0.0; 2]));
        assert!(s.window_level.is_identity());
    }

    #[test]
    fn window_level_moves_the_points_about_the_centre() {
        let tf = TransferFunction::new(
            vec![(0.0, 0.0), (100.0, 1.0)],
            vec![(0.0, [0.0; 3]), (100.0, [1.0; 3])],
        )
        .unwrap();
        let wl = WindowLevel {
            shift: 10.0,
            scale: 0.5,
        };
        let t2 = wl.apply(&tf, 0.0, 100.0).unwrap();
        assert_eq!(t2.opacity_points(), &[(35.0, 0.0), (85.0, 1.0)]);
        assert_eq!(t2.color_points()[1], (85.0, [1.0; 3]));
        // The opacity at a moved point is the original's at its source.
        for v in [0.0, 20.0, 37.5, 60.0, 99.0] {
            assert!((t2.opacity(wl.map(v, 50.0)) - tf.opacity(v)).abs() < 1e-12);
        }
        assert_eq!(WindowLevel::default().apply(&tf, 0.0, 100.0).unwrap(), tf);
    }

    #[test]
    fn keys_cycle_and_the_schedule_refines_at_rest() {
        let mut s = ViewState::new(start(), [64, 64]);
        let modes: Vec<Mode> = (0..4)
            .map(|_| {
                s.key("m");
                s.mode
            })
            .collect();
        assert_eq!(
            modes,
            [Mode::Mip, Mode::Minip, Mode::Average, Mode::Composite]
        );
        s.key("i");
        assert_eq!(s.interp, Interp::Nearest);
        assert_eq!(s.schedule(), vec![Quality::CLASSIC, QUALITIES[1]]);
        s.key("4");
        assert_eq!(s.schedule(), QUALITIES.to_vec());
        assert_eq!(s.key("4"), None, "already the rest quality");
        s.key("1");
        assert_eq!(s.schedule(), vec![Quality::CLASSIC]);
        s.key("3");
        s.press(Button::Left, Modifiers::default(), 1.0, 1.0);
        assert_eq!(s.schedule(), vec![Quality::CLASSIC], "classic while moving");
        s.release();
        assert_eq!(s.schedule().last(), Some(&QUALITIES[2]));
        let presets: Vec<_> = (0..4)
            .map(|_| {
                s.key("t");
                s.preset.unwrap()
            })
            .collect();
        assert_eq!(
            presets,
            [Preset::Grey, Preset::CtBone, Preset::Mr, Preset::Grey]
        );
        for (k, a) in [
            ("s", Action::Save),
            ("p", Action::Print),
            ("h", Action::Help),
            ("q", Action::Quit),
            ("Escape", Action::Quit),
        ] {
            assert_eq!(s.key(k), Some(a));
        }
        assert_eq!(s.key("x"), None);
        // Every bound key is listed.
        let help = bindings_help();
        for k in [
            "m", "i", "1 2 3 4", "t", "r", "s", "p", "h", "q, Esc", "wheel",
        ] {
            assert!(help.contains(k), "{k}");
        }
    }

    #[test]
    fn settings_follow_the_mode() {
        let mut s = ViewState::new(start(), [64, 64]);
        let base = RenderSettings {
            preintegrated: true,
            ..RenderSettings::default()
        };
        let c = s.settings(&base, QUALITIES[2]);
        assert_eq!(
            (c.supersample, c.slice_samples, c.preintegrated),
            (3, 3, true)
        );
        s.key("m");
        let m = s.settings(&base, QUALITIES[2]);
        assert_eq!(
            (m.mode, m.supersample, m.slice_samples, m.preintegrated),
            (Mode::Mip, 3, 1, false)
        );
        m.validate().unwrap();
    }
}
