//! Scene files: every render parameter in one TOML file.
//!
//! A scene names the volume (relative paths resolve against the scene file's folder), the
//! transfer functions, lights and material, depth cueing, the view and the render settings.
//! Absent fields take their defaults; `shearwarp render` flags override a scene's fields.
//! [`Scene::to_toml`] and [`Scene::from_toml`] round-trip.
//!
//! ```toml
//! [volume]
//! path = "brainsmall.den"
//! [transfer]
//! opacity = [[0, 0], [24, 1], [255, 1]]
//! gradient_opacity = [[0, 0], [5, 0], [20, 1], [221, 1]]
//! min_opacity = 0.05
//! [[lights]]
//! direction = [0.3, 0.3, 1.0]
//! [view]
//! rotate = ["y:130", "x:-15"]
//! [render]
//! crop = "10:118,:,20mm:"     # voxels, or millimetres from the first voxel; ends optional
//! clip = [[0, 0, 1, 0]]       # keeps N · p ≥ D, p in mm from the volume's centre
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::classify::{ClassifyOptions, Mode, NanPolicy};
use crate::error::{Error, Result};
use crate::factor::{AnatomicalView, Axis, View};
use crate::loaders::{Endian, LoadOptions, RawSpec};
use crate::settings::{Interp, RenderSettings};
use crate::shading::{DepthCue, Light, Lighting, Material};
use crate::transfer::{default_for, Preset, TransferFunction};
use crate::volume::{Direction, SampleType, Volume};

/// A complete render description.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scene {
    /// The volume and how to read it.
    pub volume: VolumeSpec,
    /// Transfer functions.
    pub transfer: TransferSpec,
    /// Directional lights; none means no shading.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub lights: Vec<LightSpec>,
    /// The material (used when there are lights).
    pub material: MaterialSpec,
    /// Two-sided lighting (`|n·l|`).
    pub two_sided: bool,
    /// Depth cueing, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth_cue: Option<DepthCueSpec>,
    /// The view.
    pub view: ViewSpec,
    /// Render settings.
    pub render: RenderSpec,
}

/// The volume file and, for raw files, its layout.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VolumeSpec {
    /// Path (relative to the scene file); none means the built-in demo volume.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub path: Option<PathBuf>,
    /// Raw dimensions (reads the file as raw).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dims: Option<[usize; 3]>,
    /// Raw sample type: u8, u16, i16, f32.
    #[serde(rename = "type", skip_serializing_if = "Option::is_none")]
    pub sample_type: Option<SampleType>,
    /// Raw byte order: little or big.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub endian: Option<Endian>,
    /// Raw header bytes to skip.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub header_bytes: Option<u64>,
    /// Spacing override.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spacing: Option<[f64; 3]>,
    /// NaN policy: error, transparent, zero.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nan: Option<NanPolicy>,
    /// The point-data array of a `.vti` file that holds several.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub array: Option<String>,
    /// The volume of a 4D NIfTI file (default 0, the first).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<usize>,
    /// The DICOM series (its SeriesInstanceUID) of a folder that holds several.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub series: Option<String>,
    /// With `path`, further DICOM files of its series: a series given file by file (relative
    /// to the scene file).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub files: Vec<PathBuf>,
}

/// Transfer functions.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TransferSpec {
    /// Base preset: grey, ct-bone, mr (default: chosen from the data, see
    /// [`crate::transfer::default_for`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub preset: Option<Preset>,
    /// Opacity points `[value, opacity]` (replace the preset's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub opacity: Option<Vec<[f64; 2]>>,
    /// Colour points `[value, r, g, b]` (replace the preset's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub color: Option<Vec<[f64; 4]>>,
    /// Gradient-magnitude opacity ramp `[magnitude, factor]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gradient_opacity: Option<Vec<[f64; 2]>>,
    /// Voxels at or under this opacity are empty.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_opacity: Option<f64>,
    /// A grey window `[center, width]`, as radiology viewers set it: the colour ramps from
    /// black at center − width/2 to white at center + width/2 (in every mode; the opacity is
    /// left as it is). Without it the intensity modes get a grey window over the data's
    /// robust range.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub window: Option<[f64; 2]>,
}

/// One light.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightSpec {
    /// The direction the light travels, in eye space (x right, y down the image, z into the
    /// screen; VolPack's convention, see [`crate::shading::Light`]).
    pub direction: [f64; 3],
    /// Colour (default white).
    #[serde(default = "white")]
    pub color: [f64; 3],
}

fn white() -> [f64; 3] {
    [1.0; 3]
}

impl LightSpec {
    /// Parses `DX,DY,DZ` (a white light) or `DX,DY,DZ,R,G,B`.
    pub fn parse(s: &str) -> Result<LightSpec> {
        match numbers(s)?.as_slice() {
            [x, y, z] => Ok(LightSpec {
                direction: [*x, *y, *z],
                color: [1.0; 3],
            }),
            [x, y, z, r, g, b] => Ok(LightSpec {
                direction: [*x, *y, *z],
                color: [*r, *g, *b],
            }),
            _ => Err(Error::invalid("a light is DX,DY,DZ or DX,DY,DZ,R,G,B")),
        }
    }
}

impl MaterialSpec {
    /// Parses `AMBIENT,DIFFUSE,SPECULAR,SHININESS` (grey coefficients).
    pub fn parse(s: &str) -> Result<MaterialSpec> {
        let [ambient, diffuse, specular, shininess] = <[f64; 4]>::try_from(numbers(s)?)
            .map_err(|_| Error::invalid("a material is AMBIENT,DIFFUSE,SPECULAR,SHININESS"))?;
        Ok(MaterialSpec {
            ambient: [ambient; 3],
            diffuse: [diffuse; 3],
            specular: [specular; 3],
            shininess,
        })
    }
}

impl DepthCueSpec {
    /// Parses `FRONT,DENSITY`.
    pub fn parse(s: &str) -> Result<DepthCueSpec> {
        let [front, density] = <[f64; 2]>::try_from(numbers(s)?)
            .map_err(|_| Error::invalid("depth cueing is FRONT,DENSITY"))?;
        Ok(DepthCueSpec { front, density })
    }
}

/// Comma-separated finite numbers.
fn numbers(s: &str) -> Result<Vec<f64>> {
    s.split(',')
        .map(|t| match t.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(Error::invalid(format!("'{t}' is not finite"))),
            Err(_) => Err(Error::invalid(format!("'{t}' is not a number"))),
        })
        .collect()
}

/// Material coefficients (each a grey level or RGB).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MaterialSpec {
    /// Ambient.
    pub ambient: [f64; 3],
    /// Diffuse.
    pub diffuse: [f64; 3],
    /// Specular.
    pub specular: [f64; 3],
    /// Shininess exponent.
    pub shininess: f64,
}

impl Default for MaterialSpec {
    fn default() -> Self {
        let m = Material::default();
        MaterialSpec {
            ambient: m.ambient,
            diffuse: m.diffuse,
            specular: m.specular,
            shininess: m.shininess,
        }
    }
}

/// Depth cueing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthCueSpec {
    /// Fog transparency at the front.
    pub front: f64,
    /// Fog density.
    pub density: f64,
}

/// The view.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ViewSpec {
    /// A view from one side of the patient (`anterior`, `posterior`, `left`, `right`,
    /// `superior`, `inferior`), before the rotations.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub anatomical: Option<AnatomicalView>,
    /// Rotations `AXIS:DEGREES`, each applied after the ones before.
    pub rotate: Vec<String>,
    /// Image size `[width, height]`.
    pub size: [usize; 2],
    /// Zoom.
    pub zoom: f64,
    /// Pan `[right, down]`: the volume's centre from the image's, in image sides
    /// ([`crate::ViewBuilder::pan`]).
    #[serde(skip_serializing_if = "is_no_pan")]
    pub pan: [f64; 2],
    /// A perspective view's field of view in degrees ([`crate::ViewBuilder::perspective`]);
    /// none: orthographic.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub perspective: Option<f64>,
    /// Turntable frames.
    pub frames: usize,
    /// Degrees about y between frames.
    pub step_deg: f64,
}

impl Default for ViewSpec {
    fn default() -> Self {
        ViewSpec {
            anatomical: None,
            rotate: Vec::new(),
            size: [256, 256],
            zoom: 1.0,
            pan: [0.0; 2],
            perspective: None,
            frames: 1,
            step_deg: 5.0,
        }
    }
}

/// Render settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderSpec {
    /// composite, mip, minip, average.
    pub mode: Mode,
    /// bilinear or nearest.
    pub interp: Interp,
    /// Early termination opacity (1 = off).
    pub max_opacity: f32,
    /// Background RGBA (straight alpha).
    pub background: [f32; 4],
    /// Write a grey image (luminance) instead of RGBA.
    pub grey: bool,
    /// Intermediate-image samples per voxel along each slice axis (1 = classic shear-warp).
    pub supersample: usize,
    /// Samples per slice spacing along the ray (1 = one per slice).
    pub slice_samples: usize,
    /// Crop box `"X0:X1,Y0:Y1,Z0:Z1"`: voxels `X0 ≤ x < X1` (or millimetres from the first
    /// voxel, `"40mm"`), either end may be left out (see [`crate::Crop::parse`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub crop: Option<CropText>,
    /// Clip planes `[NX, NY, NZ, D]`, each keeping the points p with N · p ≥ D (p in mm from
    /// the centre of the voxel grid, along the volume's axes); at most six.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub clip: Vec<PlaneSpec>,
    /// Pre-integrated classification ([`RenderSettings::preintegrated`]).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub preintegrated: bool,
    /// Normals per sample ([`RenderSettings::sample_normals`]).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub sample_normals: bool,
    /// One-pass shadows ([`RenderSettings::shadows`]), cast by light `shadow_light` with
    /// bias `shadow_bias` slices.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub shadows: bool,
    /// The light that casts shadows (an index into `[[lights]]`, from 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub shadow_light: usize,
    /// Slices between a sample and the nearest slice that can shadow it.
    #[serde(skip_serializing_if = "is_default_bias")]
    pub shadow_bias: usize,
}

fn is_no_pan(p: &[f64; 2]) -> bool {
    *p == [0.0; 2]
}

fn is_zero(x: &usize) -> bool {
    *x == 0
}

fn is_default_bias(x: &usize) -> bool {
    *x == crate::settings::Shadows::default().bias
}

/// A crop box as scene files write it (`"20:108,:,10mm:"`), checked when the scene is read
/// so that a bad one is reported with the file's line.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(transparent)]
pub struct CropText(pub String);

impl<'de> Deserialize<'de> for CropText {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        crate::clip::Crop::parse(&s).map_err(serde::de::Error::custom)?;
        Ok(CropText(s))
    }
}

/// A clip plane as scene files write it, `[NX, NY, NZ, D]`, checked when the scene is read.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(transparent)]
pub struct PlaneSpec(pub [f64; 4]);

impl PlaneSpec {
    fn plane(self) -> crate::clip::ClipPlane {
        let [x, y, z, d] = self.0;
        crate::clip::ClipPlane {
            normal: [x, y, z],
            offset: d,
        }
    }
}

impl<'de> Deserialize<'de> for PlaneSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let p = PlaneSpec(<[f64; 4]>::deserialize(d)?);
        p.plane().validate().map_err(serde::de::Error::custom)?;
        Ok(p)
    }
}

impl Default for RenderSpec {
    fn default() -> Self {
        RenderSpec {
            mode: Mode::Composite,
            interp: Interp::Bilinear,
            max_opacity: 1.0,
            background: [0.0, 0.0, 0.0, 1.0],
            grey: false,
            supersample: 1,
            slice_samples: 1,
            crop: None,
            clip: Vec::new(),
            preintegrated: false,
            sample_normals: false,
            shadows: false,
            shadow_light: 0,
            shadow_bias: crate::settings::Shadows::default().bias,
        }
    }
}

impl Scene {
    /// The built-in demo: VolPack's example scene on the embedded `brainsmall.den`.
    pub fn demo() -> Scene {
        Scene::from_toml(DEMO_SCENE, Path::new(".")).expect("built-in scene parses")
    }

    /// Parses a scene; relative paths resolve against `base` (the scene file's folder).
    pub fn from_toml(text: &str, base: &Path) -> Result<Scene> {
        let mut s: Scene =
            toml::from_str(text).map_err(|e| Error::format("scene", e.to_string()))?;
        if let Some(p) = &s.volume.path {
            if p.is_relative() {
                s.volume.path = Some(base.join(p));
            }
        }
        for p in &mut s.volume.files {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        Ok(s)
    }

    /// Reads a scene file.
    pub fn load(path: &Path) -> Result<Scene> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let base = path.parent().unwrap_or(Path::new("."));
        Scene::from_toml(&text, base).map_err(|e| match e {
            Error::Format { msg, .. } => Error::format(path, msg),
            e => e,
        })
    }

    /// Writes the scene as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("scene serialises")
    }

    /// Loads the scene's volume and classifies it for rendering, its transfer function over
    /// the volume's value range (as `shearwarp compare` does).
    pub fn renderer(&self) -> Result<(Volume, crate::Renderer)> {
        let vol = self.load_volume()?;
        let tf = self.transfer_for(&vol)?;
        let r = crate::Renderer::new(&vol, &tf, self.classify_options()?)?;
        Ok((vol, r))
    }

    /// Loads the volume the scene names (the demo volume when it names none).
    pub fn load_volume(&self) -> Result<Volume> {
        self.load_volume_within(None)
    }

    /// [`Scene::load_volume`], refusing a file whose samples would need more than
    /// `max_memory` bytes before they are read.
    pub fn load_volume_within(&self, max_memory: Option<u64>) -> Result<Volume> {
        let v = &self.volume;
        let mut vol = match &v.path {
            None => crate::demo_volume()?,
            Some(p) => {
                let raw = match (&v.dims, &v.sample_type) {
                    (Some(dims), Some(t)) => Some(RawSpec {
                        dims: *dims,
                        sample_type: *t,
                        endian: v.endian.unwrap_or_default(),
                        header_bytes: v.header_bytes.unwrap_or(0),
                    }),
                    (None, None) => None,
                    _ => return Err(Error::invalid("a raw volume needs both dims and type")),
                };
                let opts = LoadOptions {
                    raw,
                    array: v.array.clone(),
                    frame: v.frame,
                    series: v.series.clone(),
                    max_memory,
                    ..LoadOptions::default()
                };
                let mut paths = vec![p.clone()];
                paths.extend(v.files.iter().cloned());
                crate::loaders::load_files_with_info(&paths, &opts)?.0
            }
        };
        if let Some(s) = v.spacing {
            vol.set_spacing(s)?;
        }
        Ok(vol)
    }

    /// Classification options.
    pub fn classify_options(&self) -> Result<ClassifyOptions> {
        Ok(ClassifyOptions {
            nan: self.volume.nan.unwrap_or_default(),
            shading: !self.lights.is_empty() && self.render.mode == Mode::Composite,
            max_memory: None,
        })
    }

    /// The transfer function for `vol`: the scene's preset over the volume's value range, or,
    /// when the scene names none, the one the data suggests ([`default_for`]: CT bone for CT,
    /// else MR over the range above the background); the scene's points on top.
    /// The intensity modes (MIP, MinIP, average) show the colour alone: without a preset or
    /// colour points of the scene's, they get a grey window over the data's robust range
    /// (not a preset's colours, which would paint the air); `window` sets it in any mode.
    pub fn transfer_for(&self, vol: &Volume) -> Result<TransferFunction> {
        let tr = &self.transfer;
        // The data's choice costs a histogram pass: made only where it shows, not when the
        // scene's own points replace the base wholesale (as VolPack's scene does).
        let replaced = tr.opacity.is_some() && tr.color.is_some();
        let default_window = self.default_window_applies();
        let d = ((tr.preset.is_none() && !replaced) || default_window).then(|| default_for(vol));
        let tf = match (tr.preset, &d) {
            (None, Some(d)) => self.transfer_over(d.preset, d.lo, d.hi)?,
            (p, _) => {
                let st = vol.stats(1);
                self.transfer_over(p.unwrap_or(Preset::Mr), st.min, st.max)?
            }
        };
        let window = match (tr.window, &d) {
            (Some([c, w]), _) if !(c.is_finite() && w.is_finite() && w > 0.0) => {
                return Err(Error::invalid(format!(
                    "window [{c}, {w}] needs a finite center and a positive width"
                )))
            }
            (Some([c, w]), _) => Some((c - w / 2.0, c + w / 2.0)),
            (None, Some(d)) if default_window => Some((d.window[0], d.window[1])),
            _ => None,
        };
        match window {
            Some((lo, hi)) => tf.with_color(vec![(lo, [0.0; 3]), (hi, [1.0; 3])]),
            None => Ok(tf),
        }
    }

    /// Whether an intensity mode gets the data's grey window: the scene sets no window, no
    /// preset and no colour of its own.
    fn default_window_applies(&self) -> bool {
        let tr = &self.transfer;
        self.render.mode.is_intensity()
            && tr.window.is_none()
            && tr.preset.is_none()
            && tr.color.is_none()
    }

    /// The scene with the default transfer function `vol` gets written out (the preset, and
    /// for a range-relative one its points), so that a written scene renders the same image
    /// without the choice being made again. A scene that names a preset is left as it is.
    pub fn with_default_transfer_recorded(mut self, vol: &Volume) -> Result<Scene> {
        if self.transfer.preset.is_none() {
            let d = default_for(vol);
            if self.default_window_applies() {
                let [lo, hi] = d.window;
                self.transfer.window = Some([(lo + hi) / 2.0, hi - lo]);
            }
            let tf = self.transfer_over(d.preset, d.lo, d.hi)?;
            self.transfer.preset = Some(d.preset);
            if d.preset != Preset::CtBone {
                self.transfer.opacity =
                    Some(tf.opacity_points().iter().map(|p| [p.0, p.1]).collect());
                self.transfer.color = Some(
                    tf.color_points()
                        .iter()
                        .map(|p| [p.0, p.1[0], p.1[1], p.1[2]])
                        .collect(),
                );
            }
        }
        Ok(self)
    }

    /// The transfer function for a volume of the given type and value range (the preset by
    /// sample type when the scene names none: CT bone for i16, else MR). [`Scene::transfer_for`]
    /// chooses from the data instead.
    pub fn transfer_function(&self, t: SampleType, lo: f64, hi: f64) -> Result<TransferFunction> {
        let preset = match &self.transfer.preset {
            Some(p) => *p,
            None if t == SampleType::I16 => Preset::CtBone,
            None => Preset::Mr,
        };
        self.transfer_over(preset, lo, hi)
    }

    /// `preset` over [lo, hi] with the scene's points, gradient ramp and minimum on top.
    fn transfer_over(&self, preset: Preset, lo: f64, hi: f64) -> Result<TransferFunction> {
        let tr = &self.transfer;
        let mut tf = TransferFunction::preset(preset, lo, hi);
        if let Some(o) = &tr.opacity {
            tf = tf.with_opacity(o.iter().map(|p| (p[0], p[1])).collect())?;
        }
        if let Some(c) = &tr.color {
            tf = tf.with_color(c.iter().map(|p| (p[0], [p[1], p[2], p[3]])).collect())?;
        }
        if let Some(g) = &tr.gradient_opacity {
            tf = tf.with_gradient_opacity(g.iter().map(|p| (p[0], p[1])).collect())?;
        }
        if let Some(m) = tr.min_opacity {
            tf = tf.with_min_opacity(m)?;
        }
        Ok(tf)
    }

    /// The lighting, if the scene has lights.
    pub fn lighting(&self) -> Option<Lighting> {
        if self.lights.is_empty() {
            return None;
        }
        let m = &self.material;
        Some(Lighting {
            lights: self
                .lights
                .iter()
                .map(|l| Light {
                    direction: l.direction,
                    color: l.color,
                })
                .collect(),
            material: Material {
                ambient: m.ambient,
                diffuse: m.diffuse,
                specular: m.specular,
                shininess: m.shininess,
            },
            two_sided: self.two_sided,
        })
    }

    /// The first view of the turntable.
    pub fn view(&self) -> Result<View> {
        self.view_for(None)
    }

    /// The first view of the turntable for a volume whose voxel axes point along `direction`
    /// (what an anatomical view needs; none: the stored axes are taken as RAS).
    pub fn view_for(&self, direction: Option<Direction>) -> Result<View> {
        let v = &self.view;
        let mut b = View::builder()
            .size(v.size[0], v.size[1])
            .zoom(v.zoom)
            .pan(v.pan);
        if let Some(a) = v.anatomical {
            b = b.rotation(a.rotation(direction));
        }
        for r in &v.rotate {
            let (ax, deg) = parse_rotation(r)?;
            b = b.rotate(ax, deg);
        }
        if let Some(fov) = v.perspective {
            b = b.perspective(fov);
        }
        b.build()
    }

    /// All views of the turntable: frame `i` is the first view rotated `i · step_deg` more
    /// about y.
    pub fn views(&self) -> Result<Vec<View>> {
        self.views_for(None)
    }

    /// [`Scene::views`] for a volume whose voxel axes point along `direction`.
    pub fn views_for(&self, direction: Option<Direction>) -> Result<Vec<View>> {
        if self.view.frames == 0 {
            return Err(Error::invalid("frames must be at least 1"));
        }
        if !self.view.step_deg.is_finite() {
            return Err(Error::invalid("step_deg must be a finite number"));
        }
        let v0 = self.view_for(direction)?;
        Ok((0..self.view.frames)
            .map(|i| v0.rotated(Axis::Y, self.view.step_deg * i as f64))
            .collect())
    }

    /// The render settings.
    pub fn settings(&self) -> Result<RenderSettings> {
        let r = &self.render;
        let b = r.background;
        if b.iter().any(|c| !c.is_finite() || !(0.0..=1.0).contains(c)) {
            return Err(Error::invalid("background components must be in [0, 1]"));
        }
        let s = RenderSettings {
            mode: r.mode,
            interp: r.interp,
            max_opacity: r.max_opacity,
            background: [b[0] * b[3], b[1] * b[3], b[2] * b[3], b[3]],
            max_memory: crate::settings::DEFAULT_MAX_MEMORY,
            lighting: self.lighting(),
            depth_cue: self.depth_cue.as_ref().map(|d| DepthCue {
                front: d.front,
                density: d.density,
            }),
            supersample: r.supersample,
            slice_samples: r.slice_samples,
            clip: crate::clip::Clip {
                crop: r
                    .crop
                    .as_ref()
                    .map(|c| crate::clip::Crop::parse(&c.0))
                    .transpose()?,
                planes: r.clip.iter().map(|p| p.plane()).collect(),
            },
            preintegrated: r.preintegrated,
            sample_normals: r.sample_normals,
            shadows: r.shadows.then_some(crate::settings::Shadows {
                light: r.shadow_light,
                bias: r.shadow_bias,
            }),
        };
        s.validate()?;
        Ok(s)
    }
}

/// `AXIS:DEGREES` as [`parse_rotation`] reads it, the angle in full (it reads back as the
/// same number).
pub fn rotation_text(axis: Axis, deg: f64) -> String {
    let a = match axis {
        Axis::X => "x",
        Axis::Y => "y",
        Axis::Z => "z",
    };
    format!("{a}:{deg}")
}

/// Parses `AXIS:DEGREES`.
pub fn parse_rotation(r: &str) -> Result<(Axis, f64)> {
    let (ax, deg) = r
        .split_once(':')
        .ok_or_else(|| {
            Error::invalid(format!(
                "rotation '{r}' is not AXIS:DEGREES (an axis x, y or z and an angle, e.g. y:30 or x:-90)"
            ))
        })?;
    let deg: f64 = deg
        .trim()
        .parse()
        .map_err(|_| Error::invalid(format!("rotation '{r}': '{deg}' is not a number")))?;
    if !deg.is_finite() {
        return Err(Error::invalid(format!("rotation '{r}' is not finite")));
    }
    Ok((Axis::parse(ax)?, deg))
}

/// VolPack's example scene (its `vpbench.c` and example programs) without a volume path, so
/// that it renders the embedded `brainsmall.den`. `data/volpack-example.toml` is the same scene
/// naming the file.
pub const DEMO_SCENE: &str = r#"
two_sided = false

[transfer]
preset = "grey"
opacity = [[0, 0], [24, 1], [255, 1]]
color = [[0, 1, 1, 1], [255, 1, 1, 1]]
gradient_opacity = [[0, 0], [5, 0], [20, 1], [221, 1]]
min_opacity = 0.05

[[lights]]
direction = [0.3, 0.3, 1.0]
color = [1, 1, 1]

[material]
ambient = [0.18, 0.18, 0.18]
diffuse = [0.35, 0.35, 0.35]
specular = [0.39, 0.39, 0.39]
shininess = 10

[depth_cue]
front = 1.4
density = 1.5

[view]
rotate = ["y:130", "x:-15"]
size = [256, 256]
zoom = 1.0
frames = 1
step_deg = 5

[render]
mode = "composite"
interp = "bilinear"
max_opacity = 0.95
background = [0, 0, 0, 1]
grey = true
"#;
