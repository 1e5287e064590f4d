//! Render settings: what a view is rendered with besides its geometry, and the vocabulary
//! the renderer, the ray caster, the report and scene files share for it.

use crate::classify::{ClassifiedVolume, Mode};
use crate::clip::Clip;
use crate::error::{Error, Result};
use crate::shading::{DepthCue, Lighting, ShadeTable};

/// Sampling within a slice.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Interp {
    /// Nearest voxel.
    Nearest,
    /// Bilinear blend of the four neighbouring voxels (within a slice; `trilinear` also
    /// names it).
    #[default]
    #[serde(alias = "linear", alias = "trilinear")]
    Bilinear,
}

impl Interp {
    /// Parses `nearest` or `bilinear` (also `trilinear`, which means bilinear here).
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "nearest" => Ok(Interp::Nearest),
            "bilinear" | "linear" | "trilinear" => Ok(Interp::Bilinear),
            _ => Err(Error::invalid(format!(
                "unknown interpolation '{s}' (nearest, bilinear)"
            ))),
        }
    }
}

/// Settings that do not change the geometry of a view.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    /// How samples combine along a ray.
    pub mode: Mode,
    /// Sampling within a slice.
    pub interp: Interp,
    /// Early ray termination threshold (composite mode); 1.0 = off.
    pub max_opacity: f32,
    /// Background, premultiplied RGBA.
    pub background: [f32; 4],
    /// Largest intermediate image, in bytes, a render may allocate.
    pub max_memory: u64,
    /// Phong shading (composite mode). The one switch for lighting: a [`crate::Renderer`]
    /// built without normals makes them on the first lit frame.
    pub lighting: Option<Lighting>,
    /// Depth cueing (composite mode).
    pub depth_cue: Option<DepthCue>,
    /// Intermediate-image samples per voxel along each slice axis: 1 is classic shear-warp;
    /// `s` composites `s²` sub-pixel phases (each with one set of bilinear weights per slice)
    /// for about `s²` times the work, so that magnified views keep detail the 2D warp would
    /// blur. 1 to [`MAX_SUPERSAMPLE`].
    pub supersample: usize,
    /// Composite mode: samples per slice spacing along the ray. 1 is classic shear-warp (one
    /// sample per slice); `m` adds `m − 1` planes between neighbouring slices, each blended
    /// from both slices with one set of eight (trilinear) weights, for about `m` times the
    /// work and `m` times denser sampling along the ray. 1 to [`MAX_SUPERSAMPLE`].
    pub slice_samples: usize,
    /// What the render cuts away: a crop box and clip planes (none by default). Applied to
    /// the encoding's spans, so that changing it needs no reclassification.
    pub clip: Clip,
    /// Composite mode: pre-integrated classification (the transfer function applied to the
    /// interpolated scalar between consecutive slices, [`crate::classify::PreIntegration`])
    /// instead of interpolating classified voxels. Bilinear; supersampled within slices and
    /// along the ray as asked (`slice_samples` segments between two slices); composites every
    /// voxel of the blocks a segment can be seen in, several times the classic frame's time.
    pub preintegrated: bool,
    /// Composite mode, lit: shade each sample with the normal of the voxels' gradients
    /// (central differences smoothed by ¼ ½ ¼ along each axis) interpolated at the sample,
    /// instead of interpolating colours each voxel was shaded with by its own normal. Thin or
    /// sharp surfaces then shade smoothly between voxels rather than in a grain one voxel
    /// wide, and values that alternate from slice to slice no longer band the shading. Shear-warp does it with `preintegrated` (the
    /// path that samples scalars); the ray caster with either of its classifications.
    pub sample_normals: bool,
    /// Composite mode, lit: one-pass shadows cast by one light ([`Shadows`]); none by
    /// default.
    pub shadows: Option<Shadows>,
}

/// One-pass shadows, as VolPack has them (`VP_SHADOW`): the light's opacity is composited
/// slice by slice into a shadow buffer in the light's own sheared space, a few slices behind
/// the viewer's compositing of the same slices, so that each sample's light is attenuated by
/// everything between it and the light at the cost of a second, opacity-only composite.
/// The shadow light's diffuse and specular share of a sample's colour is scaled by the
/// light's transmittance there; the ambient term and the other lights are not.
///
/// The light must travel within [`MAX_SHADOW_ANGLE`] degrees of the viewing direction (the
/// light and the viewer then cross the slices in the same order); bilinear, not
/// pre-integrated. The shadow buffer has one plane per slice whatever the viewer's
/// `slice_samples`. The light's rays stop where their opacity reaches `max_opacity`, or 0.999
/// when that is 1 (early termination off).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shadows {
    /// The light that casts shadows: an index into the lighting's lights.
    pub light: usize,
    /// Slices between a sample and the nearest slice that can shadow it: 1 lets every
    /// slice nearer the light shadow it; more keeps a surface from shadowing itself where
    /// interpolation spreads it over neighbouring slices (VolPack's `shadow_bias`).
    /// 1 to [`MAX_SHADOW_BIAS`].
    pub bias: usize,
}

impl Default for Shadows {
    /// The first light, bias 2.
    fn default() -> Self {
        Shadows { light: 0, bias: 2 }
    }
}

/// The largest angle, in degrees, between the shadow light's direction of travel and the
/// viewing direction.
pub const MAX_SHADOW_ANGLE: f64 = 45.0;

/// The largest shadow bias, in slices.
pub const MAX_SHADOW_BIAS: usize = 16;

/// The largest supersampling factor (within slices and along the ray).
pub const MAX_SUPERSAMPLE: usize = 8;

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            mode: Mode::Composite,
            interp: Interp::Bilinear,
            max_opacity: 1.0,
            background: [0.0, 0.0, 0.0, 1.0],
            max_memory: DEFAULT_MAX_MEMORY,
            lighting: None,
            depth_cue: None,
            supersample: 1,
            slice_samples: 1,
            clip: Clip::default(),
            preintegrated: false,
            sample_normals: false,
            shadows: None,
        }
    }
}

/// The default memory limit for one render's buffers: 4 GiB.
pub const DEFAULT_MAX_MEMORY: u64 = 4 << 30;

impl RenderSettings {
    /// Checks the settings for nonsense values.
    pub fn validate(&self) -> Result<()> {
        if !(self.max_opacity > 0.0 && self.max_opacity <= 1.0) {
            return Err(Error::invalid(format!(
                "max opacity {} must be in (0, 1]",
                self.max_opacity
            )));
        }
        if self
            .background
            .iter()
            .any(|c| !c.is_finite() || !(0.0..=1.0).contains(c))
        {
            return Err(Error::invalid("background components must be in [0, 1]"));
        }
        if !(1..=MAX_SUPERSAMPLE).contains(&self.supersample) {
            return Err(Error::invalid(format!(
                "supersampling factor {} must be 1 to {MAX_SUPERSAMPLE}",
                self.supersample
            )));
        }
        if !(1..=MAX_SUPERSAMPLE).contains(&self.slice_samples) {
            return Err(Error::invalid(format!(
                "samples per slice {} must be 1 to {MAX_SUPERSAMPLE}",
                self.slice_samples
            )));
        }
        self.clip.validate()?;
        if self.preintegrated {
            self.composite_bilinear(
                "pre-integration applies",
                "pre-integration samples bilinearly",
            )?;
        }
        if self.sample_normals {
            self.composite_bilinear(
                "normals per sample apply",
                "normals per sample interpolate the gradients",
            )?;
            if self.shadows.is_some() {
                return Err(Error::invalid(
                    "shadows and normals per sample cannot be combined",
                ));
            }
        }
        if let Some(l) = &self.lighting {
            l.validate()?;
        }
        if let Some(sh) = &self.shadows {
            self.validate_shadows(sh)?;
        }
        if let Some(d) = &self.depth_cue {
            d.validate()?;
        }
        Ok(())
    }
}

impl RenderSettings {
    /// What shear-warp needs beyond [`RenderSettings::validate`] (which the ray caster's
    /// settings pass too): normals per sample, when lit, only with pre-integration.
    pub fn validate_shear_warp(&self) -> Result<()> {
        self.validate()?;
        if self.sample_normals && self.lighting.is_some() && !self.preintegrated {
            return Err(Error::invalid(
                "shear-warp shades with normals per sample only when pre-integrated (add \
                 --preintegrated, or `preintegrated = true` in the scene's [render])",
            ));
        }
        Ok(())
    }

    /// What a perspective shear-warp frame needs of the settings: composite mode, bilinear,
    /// one sample per slice, none of pre-integration, shadows, normals per sample and cuts
    /// (which the perspective compositor does not have); each refused by name.
    pub fn validate_perspective(&self) -> Result<()> {
        self.validate_shear_warp()?;
        self.composite_bilinear("perspective views apply", "perspective views")?;
        let refuse = |what: &str| {
            Err(Error::invalid(format!(
                "perspective views do not take {what} (orthographic views do)"
            )))
        };
        if self.slice_samples > 1 {
            return refuse("--slice-samples above 1");
        }
        if self.preintegrated {
            return refuse("--preintegrated");
        }
        if self.shadows.is_some() {
            return refuse("--shadows");
        }
        if self.sample_normals {
            return refuse("--sample-normals");
        }
        if !self.clip.is_none() {
            return refuse("a crop box or clip planes");
        }
        Ok(())
    }

    /// An error unless the mode is composite and the interpolation bilinear, each naming
    /// the feature that needs it.
    fn composite_bilinear(&self, applies: &str, samples: &str) -> Result<()> {
        if self.mode != Mode::Composite {
            return Err(Error::invalid(format!("{applies} to composite mode only")));
        }
        if self.interp != Interp::Bilinear {
            return Err(Error::invalid(format!(
                "{samples}: interpolation must be bilinear"
            )));
        }
        Ok(())
    }

    /// What one-pass shadows need of the other settings and of the light.
    fn validate_shadows(&self, sh: &Shadows) -> Result<()> {
        if self.mode != Mode::Composite {
            return Err(Error::invalid("shadows apply to composite mode only"));
        }
        let Some(lighting) = &self.lighting else {
            return Err(Error::invalid(
                "shadows need lighting (a light to cast them)",
            ));
        };
        let Some(light) = lighting.lights.get(sh.light) else {
            return Err(Error::invalid(format!(
                "shadow light {} given, the scene has {} light(s) (numbered from 0)",
                sh.light,
                lighting.lights.len()
            )));
        };
        let angle = shadow_angle(light.direction);
        // NaN (a zero direction, refused with the lights) is outside too.
        if angle.is_nan() || angle > MAX_SHADOW_ANGLE {
            return Err(Error::invalid(format!(
                "the shadow light travels {angle:.1}° from the viewing direction; one-pass \
                 shadows need it within {MAX_SHADOW_ANGLE}° (light direction [x, y, z] in view \
                 coordinates, z into the screen)"
            )));
        }
        if !(1..=MAX_SHADOW_BIAS).contains(&sh.bias) {
            return Err(Error::invalid(format!(
                "shadow bias {} must be 1 to {MAX_SHADOW_BIAS} slices",
                sh.bias
            )));
        }
        if self.interp != Interp::Bilinear {
            return Err(Error::invalid(
                "shadows sample bilinearly: interpolation must be bilinear",
            ));
        }
        if self.preintegrated {
            return Err(Error::invalid(
                "shadows and pre-integrated classification cannot be combined",
            ));
        }
        Ok(())
    }
}

/// The angle in degrees between a light's direction of travel (view coordinates) and the
/// viewing direction (view +z).
pub fn shadow_angle(direction: [f64; 3]) -> f64 {
    let d = glam::DVec3::from(direction);
    (d.z / d.length()).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Progress of long work, reported through a callback.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Progress {
    /// What is being done.
    pub stage: &'static str,
    /// Units done.
    pub done: u64,
    /// Units in all.
    pub total: u64,
}

/// The shading table a view of object rotation `rotation` needs under `settings`, shared by
/// the compositor and the ray caster: none for the intensity modes or without lights; an
/// error when the volume was classified without normals.
pub(crate) fn shade_table_for(
    cv: &ClassifiedVolume,
    rotation: glam::DMat3,
    settings: &RenderSettings,
) -> Result<Option<ShadeTable>> {
    match &settings.lighting {
        Some(l) if settings.mode == Mode::Composite => {
            require_normals(cv)?;
            Ok(Some(ShadeTable::new(l, rotation)))
        }
        _ => Ok(None),
    }
}

/// An error when the voxels' gradients for normals per sample (kept once in the volume's order
/// and once in the slice order of the view's principal axis, and smoothed in two f32 copies
/// before that) would pass the memory limit.
pub(crate) fn check_gradient_memory(
    cv: &ClassifiedVolume,
    settings: &RenderSettings,
) -> Result<()> {
    let [x, y, z] = cv.dims().map(|d| d as u64);
    let need = x
        .saturating_mul(y)
        .saturating_mul(z)
        .saturating_mul(2 * std::mem::size_of::<crate::classify::Gradient>() as u64 + 24);
    if need > settings.max_memory {
        return Err(Error::TooLarge {
            what: "the voxels' gradients for normals per sample".into(),
            need,
            limit: settings.max_memory,
        });
    }
    Ok(())
}

/// An error when `cv` was classified without normals, which lighting needs.
pub(crate) fn require_normals(cv: &ClassifiedVolume) -> Result<()> {
    if cv.has_normals() {
        Ok(())
    } else {
        Err(Error::invalid(
            "lighting needs a renderer built with shading (ClassifyOptions::shading)",
        ))
    }
}
