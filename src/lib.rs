//! # shearwarp
//!
//! Fast volume rendering by the shear-warp factorisation of the viewing
//! transformation (Lacroute & Levoy, SIGGRAPH '94).
//!
//! The pipeline, one module (or folder of named steps) per stage, data flowing one way
//! (no module imports one that uses it):
//!
//! | stage | module |
//! |---|---|
//! | volume, its files and test volumes | [`volume`], [`loaders`], [`phantom`] |
//! | transfer function | [`transfer`] |
//! | gradients, normals, shading, depth cueing | [`shading`] |
//! | classification: classes and normals per voxel, kept per occupied 8³ block | [`classify`] |
//! | run-length encoding per principal axis (spans, row-pair runs) | `rle` |
//! | factorisation of the view into shear and warp (orthographic, or perspective: sheared and scaled slices, a projective warp) | [`factor`] |
//! | render settings, crop box and clip planes | [`settings`], [`clip`] |
//! | slice compositing into the intermediate image | `composite` |
//! | 2D warp into the final image | `warp` ([`Image`]) |
//! | the renderer that runs them | [`render`] |
//! | reference ray caster (same classification and shading) | [`raycast`] |
//! | error metrics, the error-against-time report | [`metrics`], [`report`] |
//! | image output, atomic file writes | [`output`], [`files`] |
//! | scene files (every render parameter in TOML) | [`scene`] |
//! | the state of an interactive view (arcball, zoom, pan, quality schedule, keys) | [`viewer`] |
//!
//! [`Renderer`] ties them together:
//!
//! ```
//! use shearwarp::{Axis, NanPolicy, Phantom, Preset, RenderSettings, Renderer, SampleType,
//!                 TransferFunction, View};
//! let vol = Phantom::Sphere.volume(32, SampleType::U8)?;
//! let tf = TransferFunction::preset(Preset::Grey, 0.0, 255.0);
//! let renderer = Renderer::new(&vol, &tf, NanPolicy::Error)?;
//! let view = View::builder().rotate(Axis::Y, 30.0).size(64, 64).build()?;
//! let image = renderer.render(&view, &RenderSettings::default())?;
//! assert_eq!(image.width, 64);
//! # Ok::<(), shearwarp::Error>(())
//! ```
//!
//! Load a file, render it, save a PNG (through a temporary file and a rename):
//!
//! ```
//! use shearwarp::{load, save_image, Bits, LoadOptions, NanPolicy, Preset, RenderSettings,
//!                 Renderer, TransferFunction, View};
//! let vol = load("data/shepp-logan-64.nrrd".as_ref(), &LoadOptions::default())?;
//! let range = vol.stats(0); // the value range, no histogram
//! let tf = TransferFunction::preset(Preset::Grey, range.min, range.max);
//! let renderer = Renderer::new(&vol, &tf, NanPolicy::Error)?;
//! let view = View::builder().size(256, 256).build()?;
//! let image = renderer.render(&view, &RenderSettings::default())?;
//! let out = std::env::temp_dir().join("shearwarp-doc-example.png");
//! save_image(&image, &out, Bits::Eight)?;
//! # std::fs::remove_file(&out).ok();
//! # Ok::<(), shearwarp::Error>(())
//! ```

#![warn(missing_docs)]
#![deny(clippy::undocumented_unsafe_blocks)]

pub mod classify;
pub mod clip;
#[doc(hidden)]
pub mod composite;
mod cpu;
pub mod error;
pub mod factor;
pub mod files;
pub mod loaders;
pub mod metrics;
pub mod output;
pub mod phantom;
pub mod raycast;
pub mod render;
pub mod report;
#[doc(hidden)]
pub mod rle;
mod sample;
pub mod scene;
pub mod settings;
pub mod shading;
pub mod transfer;
pub mod viewer;
pub mod volume;
#[doc(hidden)]
pub mod warp;

pub use classify::{ClassifiedVolume, ClassifyOptions, Mode, NanPolicy};
pub use clip::{Bound, Clip, ClipPlane, Crop};
pub use composite::{IntermediateImage, Pixels};
pub use error::{Error, Result};
pub use factor::{
    AnatomicalView, Axis, Factorization, PerspectiveFactorization, View, ViewBuilder,
    MAX_FIELD_OF_VIEW,
};
pub use loaders::{
    load, load_files_with_info, load_with_info, save, Endian, FileInfo, Format, LoadOptions,
    RawSpec, SaveOptions,
};
pub use output::{save_image, Bits, SavePixel};
pub use phantom::Phantom;
pub use raycast::{Precision, RayCastSettings};
pub use render::Renderer;
pub use scene::Scene;
pub use settings::{Interp, Progress, RenderSettings, Shadows};
pub use shading::{DepthCue, Light, Lighting, Material};
pub use transfer::{default_for, DefaultTransfer, Preset, TransferFunction};
pub use viewer::ViewState;
pub use volume::{anatomical_letters, Direction, SampleType, Samples, Volume};
pub use warp::{FinalPixel, Image};

/// The built-in demo volume: VolPack's `brainsmall.den` (128 × 128 × 84 MRI head), embedded.
pub const DEMO_DEN: &[u8] = include_bytes!("../data/brainsmall.den");

/// Decodes the built-in demo volume.
pub fn demo_volume() -> Result<Volume> {
    loaders::decode(
        DEMO_DEN,
        Format::Den,
        std::path::Path::new("brainsmall.den"),
    )
}
