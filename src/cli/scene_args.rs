//! The options that describe a scene (volume, transfer function, lights, view, render
//! settings), shared by `render` and `compare`, and how they apply to a scene.

use std::path::PathBuf;

use clap::Args;

use shearwarp::scene::{
    parse_rotation, DepthCueSpec, LightSpec, MaterialSpec, TransferSpec, VolumeSpec,
};
use shearwarp::{
    load_files_with_info, AnatomicalView, Endian, Error, FileInfo, Interp, LoadOptions, Mode,
    NanPolicy, Preset, RawSpec, Result, SampleType, Scene, TransferFunction, Volume,
};

use super::triple;

/// How to read a raw volume file.
#[derive(Args, Clone)]
pub(super) struct VolumeArgs {
    /// Dimensions X,Y,Z of a raw file (reads the file as raw).
    #[arg(long, value_name = "X,Y,Z")]
    pub(super) dims: Option<String>,
    /// Sample type of a raw file: u8, u16, i16, f32.
    #[arg(long = "type", value_name = "TYPE")]
    pub(super) sample_type: Option<String>,
    /// Byte order of a raw file: little or big.
    #[arg(long, default_value = "little")]
    pub(super) endian: String,
    /// Bytes to skip at the start of a raw file.
    #[arg(long, default_value_t = 0)]
    pub(super) header_bytes: u64,
    /// Override the voxel spacing.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub(super) spacing: Option<String>,
    /// The point-data array to read from a .vti file that holds several.
    #[arg(long, value_name = "NAME")]
    pub(super) array: Option<String>,
    /// The volume to read from a 4D NIfTI file (0 is the first).
    #[arg(long, value_name = "T")]
    pub(super) frame: Option<usize>,
    /// The DICOM series to read (its SeriesInstanceUID) from a folder that holds several.
    #[arg(long, value_name = "UID")]
    pub(super) series: Option<String>,
}

/// Everything that describes a scene, on the command line. Options whose values may start
/// with a minus sign (lists of CT values in HU, directions, offsets) take them as written:
/// `--opacity -500:0,300:1`.
#[derive(Args)]
pub(super) struct SceneArgs {
    /// Volume file (.den, .nrrd, .nhdr, .mhd, .mha, .nii, .nii.gz, .hdr, .vti, .tif, .dcm,
    /// or raw with --dims/--type), a folder (a DICOM series or numbered slices), or the
    /// DICOM files of one series; without one (and without --scene) the built-in demo
    /// renders.
    pub(super) volume: Vec<PathBuf>,
    /// Volume file, overriding the scene's (same as the positional VOLUME).
    #[arg(long = "volume", value_name = "PATH", conflicts_with = "volume")]
    pub(super) volume_flag: Option<PathBuf>,
    /// TOML scene file holding every render parameter; the flags below override it.
    #[arg(long)]
    pub(super) scene: Option<PathBuf>,
    #[command(flatten)]
    pub(super) vol: VolumeArgs,
    /// Opacity transfer function, VALUE:OPACITY,...
    #[arg(long, value_name = "V:A,...", allow_hyphen_values = true)]
    pub(super) opacity: Option<String>,
    /// Colour transfer function, VALUE:R:G:B,... (components in [0, 1]).
    #[arg(long, value_name = "V:R:G:B,...", allow_hyphen_values = true)]
    pub(super) color: Option<String>,
    /// Opacity factor over the gradient magnitude, MAG:FACTOR,... (2D classification).
    #[arg(long, value_name = "G:A,...", allow_hyphen_values = true)]
    pub(super) gradient_opacity: Option<String>,
    /// Voxels at or under this opacity are empty.
    #[arg(long, allow_hyphen_values = true)]
    pub(super) min_opacity: Option<f64>,
    /// Grey window CENTER,WIDTH (as radiology viewers set it): the colour ramps from black to
    /// white over it, in every mode (the intensity modes get one over the data's robust range
    /// by default).
    #[arg(long, value_name = "CENTER,WIDTH", allow_hyphen_values = true)]
    pub(super) window: Option<String>,
    /// Transfer-function preset: grey, ct-bone, mr (default: chosen from the data; `info`
    /// prints the choice).
    #[arg(long)]
    pub(super) preset: Option<String>,
    /// A directional light DX,DY,DZ[,R,G,B]: the direction the light travels, in eye space (x
    /// right, y down, z into the screen; as VolPack's vpSetLight), so 1,0,0.3 lights the
    /// left side; repeat for more (up to 6). Replaces the scene's lights.
    #[arg(long, value_name = "DX,DY,DZ[,R,G,B]", allow_hyphen_values = true)]
    pub(super) light: Vec<String>,
    /// No shading (drop every light).
    #[arg(long)]
    pub(super) no_shading: bool,
    /// Material AMBIENT,DIFFUSE,SPECULAR,SHININESS (grey coefficients).
    #[arg(long, value_name = "A,D,S,E", allow_hyphen_values = true)]
    pub(super) material: Option<String>,
    /// Two-sided lighting (|n·l|).
    #[arg(long)]
    pub(super) two_sided: bool,
    /// Depth cueing FRONT,DENSITY: colour times FRONT·exp(−DENSITY·depth).
    #[arg(long, value_name = "FRONT,DENSITY", allow_hyphen_values = true)]
    pub(super) depth_cue: Option<String>,
    /// No depth cueing.
    #[arg(long)]
    pub(super) no_depth_cue: bool,
    /// A view from one side of the patient: anterior, posterior, left, right, superior or
    /// inferior (the file's orientation applied; without one the stored axes are RAS); any
    /// --rotate follows it.
    #[arg(long = "view", value_name = "SIDE")]
    pub(super) anatomical: Option<String>,
    /// Rotate the volume, AXIS:DEG; repeat, each applied after the ones before (replaces the
    /// scene's rotations).
    #[arg(long, value_name = "AXIS:DEG", allow_hyphen_values = true)]
    pub(super) rotate: Vec<String>,
    /// Image size, N or W,H.
    #[arg(long)]
    pub(super) size: Option<String>,
    /// Zoom factor (1 = the volume's largest extent spans the image).
    #[arg(long, allow_hyphen_values = true)]
    pub(super) zoom: Option<f64>,
    /// Pan DX,DY: the volume's centre moved right and down of the image's, in units of the
    /// image's smaller side.
    #[arg(long, value_name = "DX,DY", allow_hyphen_values = true)]
    pub(super) pan: Option<String>,
    /// A perspective view with this field of view in degrees (the image's smaller side at
    /// zoom 1; the eye looks at the volume's centre): above 0 and at most 150.
    #[arg(long, value_name = "FOV_DEG", allow_hyphen_values = true)]
    pub(super) perspective: Option<f64>,
    /// composite, mip, minip or average.
    #[arg(long)]
    pub(super) mode: Option<String>,
    /// Sampling within a slice: bilinear or nearest.
    #[arg(long)]
    pub(super) interp: Option<String>,
    /// Early ray termination at this opacity (1.0 = off).
    #[arg(long, allow_hyphen_values = true)]
    pub(super) max_opacity: Option<f32>,
    /// Intermediate-image samples per voxel along each slice axis, 1 to 8 (1 = classic
    /// shear-warp; s costs about s² times the compositing and keeps magnified views sharp).
    #[arg(long)]
    pub(super) supersample: Option<usize>,
    /// Samples per slice spacing along the ray, 1 to 8 (composite mode; 1 = one per slice,
    /// m adds m − 1 trilinearly blended planes between neighbouring slices).
    #[arg(long)]
    pub(super) slice_samples: Option<usize>,
    /// Pre-integrated classification: the transfer function applied to the scalar between
    /// neighbouring slices rather than to the voxels (closer to the continuous model under a
    /// steep transfer function, several times slower; composite mode, bilinear)
    #[arg(long)]
    pub(super) preintegrated: bool,
    /// Shade each sample with the normal of the gradient interpolated there, not with colours
    /// shaded per voxel: thin and sharp surfaces shade smoothly instead of in a one-voxel
    /// grain (composite mode, lit, bilinear; shear-warp needs --preintegrated with it)
    #[arg(long)]
    pub(super) sample_normals: bool,
    /// One-pass shadows cast by the first light (or --shadow-light N), which must travel
    /// within 45° of the viewing direction (composite mode, lit, bilinear)
    #[arg(long)]
    pub(super) shadows: bool,
    /// The light that casts shadows, numbered from 0 in the scene's lights (implies
    /// --shadows)
    #[arg(long, value_name = "N")]
    pub(super) shadow_light: Option<usize>,
    /// Slices between a sample and the nearest slice that can shadow it, 1 to 16 (default
    /// 2; more keeps surfaces from shadowing themselves; implies --shadows)
    #[arg(long, value_name = "SLICES")]
    pub(super) shadow_bias: Option<usize>,
    /// Crop box X0:X1,Y0:Y1,Z0:Z1: keeps voxels X0 ≤ x < X1 (a number is a voxel index, with
    /// "mm" millimetres from the first voxel); leave an end out for the volume's end
    /// (e.g. 20:108,:,10: or :,0:120mm,:). Changing it needs no reclassification.
    #[arg(long, value_name = "X0:X1,Y0:Y1,Z0:Z1", allow_hyphen_values = true)]
    pub(super) crop: Option<String>,
    /// Clip plane NX,NY,NZ,D: keeps the points p with NX·x + NY·y + NZ·z ≥ D, p in mm from
    /// the volume's centre along its axes (0,0,1,0 keeps the upper half in z); up to six.
    #[arg(long, value_name = "NX,NY,NZ,D", allow_hyphen_values = true)]
    pub(super) clip: Vec<String>,
    /// Background R,G,B[,A] in [0, 1], or "transparent".
    #[arg(long)]
    pub(super) background: Option<String>,
    /// Write a grey (luminance) image.
    #[arg(long)]
    pub(super) grey: bool,
    /// Frames of a turntable about y.
    #[arg(long)]
    pub(super) frames: Option<usize>,
    /// Degrees about y between turntable frames.
    #[arg(long, allow_hyphen_values = true)]
    pub(super) step_deg: Option<f64>,
    /// NaN/Inf voxels: error, transparent or zero.
    #[arg(long)]
    pub(super) nan: Option<String>,
}

impl VolumeArgs {
    /// Loads `path`, as raw when the dimensions and type are given, telling what the file
    /// held and how it was read.
    pub(super) fn load_with_info(&self, paths: &[PathBuf]) -> Result<(Volume, FileInfo)> {
        let raw = match (&self.dims, &self.sample_type) {
            (Some(d), Some(t)) => {
                let dims: [usize; 3] = triple(d, "--dims")?;
                if dims.contains(&0) {
                    return Err(Error::invalid("--dims must be positive"));
                }
                Some(RawSpec {
                    dims,
                    sample_type: SampleType::parse(t)?,
                    endian: Endian::parse(&self.endian)?,
                    header_bytes: self.header_bytes,
                })
            }
            (None, None) => None,
            _ => return Err(Error::invalid("a raw file needs both --dims and --type")),
        };
        let spacing = self
            .spacing
            .as_deref()
            .map(|s| triple::<f64>(s, "--spacing"))
            .transpose()?;
        load_files_with_info(
            paths,
            &LoadOptions {
                raw,
                spacing,
                array: self.array.clone(),
                frame: self.frame,
                series: self.series.clone(),
                max_memory: None,
                map_from: None,
            },
        )
    }
}

impl SceneArgs {
    /// The scene to render: the --scene file, else the demo (no volume) or defaults for the
    /// given volume, with every flag applied on top.
    pub(super) fn scene(&self) -> Result<Scene> {
        let mut sc = self.base_scene()?;
        self.apply_volume(&mut sc)?;
        self.apply_transfer(&mut sc.transfer)?;
        self.apply_lighting(&mut sc)?;
        self.apply_view(&mut sc)?;
        self.apply_render(&mut sc)?;
        Ok(sc)
    }

    /// The volume file named, positionally or by `--volume`.
    fn volume_path(&self) -> Option<PathBuf> {
        self.volume
            .first()
            .cloned()
            .or_else(|| self.volume_flag.clone())
    }

    /// The --scene file, else the demo (no volume) or defaults for the given volume: one
    /// light, the transfer function chosen from the data.
    fn base_scene(&self) -> Result<Scene> {
        let volume = self.volume_path();
        let mut sc = match (&self.scene, &volume) {
            (Some(p), _) => Scene::load(p)?,
            (None, None) => Scene::demo(),
            (None, Some(_)) => Scene {
                lights: vec![LightSpec {
                    direction: [0.3, 0.3, 1.0],
                    color: [1.0; 3],
                }],
                ..Scene::default()
            },
        };
        if let Some(p) = volume {
            sc.volume = VolumeSpec {
                path: Some(p),
                files: self.volume.iter().skip(1).cloned().collect(),
                spacing: sc.volume.spacing,
                nan: sc.volume.nan,
                ..VolumeSpec::default()
            };
        }
        Ok(sc)
    }

    /// The raw layout, spacing and NaN policy.
    fn apply_volume(&self, sc: &mut Scene) -> Result<()> {
        let v = &self.vol;
        match (&v.dims, &v.sample_type) {
            (Some(d), Some(t)) => {
                sc.volume.dims = Some(triple(d, "--dims")?);
                sc.volume.sample_type = Some(SampleType::parse(t)?);
                sc.volume.endian = Some(Endian::parse(&v.endian)?);
                sc.volume.header_bytes = Some(v.header_bytes);
            }
            (None, None) => {}
            _ => return Err(Error::invalid("a raw file needs both --dims and --type")),
        }
        if let Some(s) = &v.spacing {
            sc.volume.spacing = Some(triple(s, "--spacing")?);
        }
        if let Some(a) = &v.array {
            sc.volume.array = Some(a.clone());
        }
        if let Some(t) = v.frame {
            sc.volume.frame = Some(t);
        }
        if let Some(s) = &v.series {
            sc.volume.series = Some(s.clone());
        }
        if let Some(n) = &self.nan {
            sc.volume.nan = Some(NanPolicy::parse(n)?);
        }
        Ok(())
    }

    /// The transfer function's preset and points.
    fn apply_transfer(&self, t: &mut TransferSpec) -> Result<()> {
        if let Some(p) = &self.preset {
            t.preset = Some(Preset::parse(p)?);
            if self.scene.is_none() && self.volume.is_empty() && self.volume_flag.is_none() {
                // A preset asked for on the demo replaces its transfer function wholesale.
                t.opacity = None;
                t.color = None;
                t.gradient_opacity = None;
                t.min_opacity = None;
            }
        }
        if let Some(o) = &self.opacity {
            t.opacity = Some(
                TransferFunction::parse_opacity(o)?
                    .into_iter()
                    .map(|(v, a)| [v, a])
                    .collect(),
            );
        }
        if let Some(c) = &self.color {
            t.color = Some(
                TransferFunction::parse_color(c)?
                    .into_iter()
                    .map(|(v, c)| [v, c[0], c[1], c[2]])
                    .collect(),
            );
        }
        if let Some(g) = &self.gradient_opacity {
            t.gradient_opacity = Some(
                TransferFunction::parse_opacity(g)?
                    .into_iter()
                    .map(|(v, a)| [v, a])
                    .collect(),
            );
        }
        if let Some(m) = self.min_opacity {
            t.min_opacity = Some(m);
        }
        if let Some(w) = &self.window {
            match pair(w, "--window", "CENTER,WIDTH")? {
                [c, wd] if c.is_finite() && wd.is_finite() && wd > 0.0 => {
                    t.window = Some([c, wd]);
                }
                _ => {
                    return Err(Error::invalid(format!(
                        "--window '{w}' is not CENTER,WIDTH with a positive width (e.g. 40,400)"
                    )))
                }
            }
        }
        Ok(())
    }

    /// Lights, material and depth cueing.
    fn apply_lighting(&self, sc: &mut Scene) -> Result<()> {
        if !self.light.is_empty() {
            sc.lights = self
                .light
                .iter()
                .map(|l| LightSpec::parse(l).map_err(|e| flag("--light", e)))
                .collect::<Result<_>>()?;
        }
        if self.no_shading {
            sc.lights.clear();
        }
        if let Some(m) = &self.material {
            sc.material = MaterialSpec::parse(m).map_err(|e| flag("--material", e))?;
        }
        if self.two_sided {
            sc.two_sided = true;
        }
        if let Some(d) = &self.depth_cue {
            sc.depth_cue = Some(DepthCueSpec::parse(d).map_err(|e| flag("--depth-cue", e))?);
        }
        if self.no_depth_cue {
            sc.depth_cue = None;
        }
        Ok(())
    }

    /// Rotations, size, zoom and the turntable.
    fn apply_view(&self, sc: &mut Scene) -> Result<()> {
        if let Some(a) = &self.anatomical {
            sc.view.anatomical = Some(AnatomicalView::parse(a)?);
        }
        if !self.rotate.is_empty() {
            for r in &self.rotate {
                parse_rotation(r)?;
            }
            sc.view.rotate = self.rotate.clone();
        }
        if let Some(s) = &self.size {
            let (w, h) = parse_size(s)?;
            sc.view.size = [w, h];
        }
        if let Some(z) = self.zoom {
            sc.view.zoom = z;
        }
        if let Some(p) = &self.pan {
            sc.view.pan = pair(p, "--pan", "DX,DY")?;
        }
        if let Some(f) = self.perspective {
            sc.view.perspective = Some(f);
        }
        if let Some(f) = self.frames {
            sc.view.frames = f;
        }
        if let Some(d) = self.step_deg {
            sc.view.step_deg = d;
        }
        Ok(())
    }

    /// Mode, sampling, early termination, background and grey output.
    fn apply_render(&self, sc: &mut Scene) -> Result<()> {
        let r = &mut sc.render;
        if let Some(m) = &self.mode {
            r.mode = Mode::parse(m)?;
        }
        if let Some(i) = &self.interp {
            r.interp = Interp::parse(i)?;
        }
        if let Some(m) = self.max_opacity {
            r.max_opacity = m;
        }
        if let Some(s) = self.supersample {
            r.supersample = s;
        }
        if let Some(m) = self.slice_samples {
            r.slice_samples = m;
        }
        if self.preintegrated {
            r.preintegrated = true;
        }
        if self.sample_normals {
            r.sample_normals = true;
        }
        if self.shadows || self.shadow_light.is_some() || self.shadow_bias.is_some() {
            r.shadows = true;
        }
        if let Some(l) = self.shadow_light {
            r.shadow_light = l;
        }
        if let Some(b) = self.shadow_bias {
            r.shadow_bias = b;
        }
        if let Some(c) = &self.crop {
            shearwarp::Crop::parse(c)?;
            r.crop = Some(shearwarp::scene::CropText(c.clone()));
        }
        for c in &self.clip {
            let p = shearwarp::ClipPlane::parse(c)?;
            let [x, y, z] = p.normal;
            r.clip
                .push(shearwarp::scene::PlaneSpec([x, y, z, p.offset]));
        }
        if let Some(b) = &self.background {
            r.background = parse_background(b)?;
        }
        if self.grey {
            r.grey = true;
        }
        Ok(())
    }
}

/// Two comma-separated numbers, as option `flag` takes them (`form`, e.g. `DX,DY`).
fn pair(s: &str, flag: &str, form: &str) -> Result<[f64; 2]> {
    let bad = || Error::invalid(format!("{flag} '{s}' is not {form}"));
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| bad())?;
    <[f64; 2]>::try_from(v).map_err(|_| bad())
}

fn parse_size(s: &str) -> Result<(usize, usize)> {
    let parts: Vec<&str> = s.split(',').collect();
    let n = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|_| Error::invalid(format!("--size: '{t}' is not a whole number")))
    };
    match parts.as_slice() {
        [a] => Ok((n(a)?, n(a)?)),
        [a, b] => Ok((n(a)?, n(b)?)),
        _ => Err(Error::invalid("--size takes N or W,H")),
    }
}

fn parse_background(s: &str) -> Result<[f32; 4]> {
    // Straight RGBA (the scene premultiplies).
    if s == "transparent" {
        return Ok([0.0; 4]);
    }
    let v: Vec<f32> = s
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<f32>()
                .map_err(|_| Error::invalid(format!("--background: '{t}' is not a number")))
        })
        .collect::<Result<_>>()?;
    let (rgb, a) = match v.as_slice() {
        [r, g, b] => ([*r, *g, *b], 1.0),
        [r, g, b, a] => ([*r, *g, *b], *a),
        _ => {
            return Err(Error::invalid(
                "--background takes R,G,B[,A] or transparent",
            ))
        }
    };
    if rgb
        .iter()
        .chain([a].iter())
        .any(|c| !(0.0..=1.0).contains(c))
    {
        return Err(Error::invalid("--background components must be in [0, 1]"));
    }
    Ok([rgb[0], rgb[1], rgb[2], a])
}

/// A library error about an option's value, naming the option.
fn flag(name: &str, e: Error) -> Error {
    Error::invalid(format!("{name}: {e}"))
}
