//! The renderer: owns a classified volume and renders views of it, tying the pipeline's
//! stages together: classified volume → factorisation → intermediate image → final image.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use crate::classify::{ClassifiedVolume, ClassifyOptions, Mode};
use crate::composite::perspective::{composite_perspective, PerspectiveParams, Shade};
use crate::composite::preintegrated::{composite_preintegrated_supersampled, PreParams};
use crate::composite::shadow::{composite_shadowed_supersampled, BandCuts, ShadowParams};
use crate::composite::{composite_supersampled, CompositeParams, Cut, IntermediateImage};
use crate::error::{Error, Result};
use crate::factor::{Factorization, PerspectiveFactorization, View};
use crate::raycast::{raycast, RayCastSettings};
use crate::rle::Encodings;
use crate::settings::{
    check_gradient_memory, require_normals, shade_table_for, Progress, RenderSettings, Shadows,
};
use crate::shading::{Lighting, ShadeTable, ShadowShading};
use crate::transfer::TransferFunction;
use crate::volume::Volume;
use crate::warp::{warp_as, warp_projective, FinalPixel, Image};
use glam::{DMat3, DVec3};

pub mod warm;

/// An error unless an intermediate image of `size` pixels (before supersampling), 16 bytes a
/// pixel, `settings.supersample`² times over, fits `settings.max_memory`; `what` names it.
fn check_intermediate(
    size: [u64; 2],
    settings: &RenderSettings,
    what: impl FnOnce() -> String,
) -> Result<()> {
    let ss = settings.supersample as u64;
    let need = size[0]
        .saturating_mul(size[1])
        .saturating_mul(16)
        .saturating_mul(ss * ss);
    if need > settings.max_memory {
        return Err(Error::TooLarge {
            what: what(),
            need,
            limit: settings.max_memory,
        });
    }
    Ok(())
}

/// Renders many views of one volume classified once.
///
/// Lighting is switched on in one place, [`RenderSettings::lighting`]: a renderer built
/// without normals (`ClassifyOptions::shading` false, the default) classifies the volume
/// again with them on the first lit frame, and keeps both. Build it with `shading: true` to
/// pay for the normals up front instead.
pub struct Renderer {
    /// The classification the renderer was built with, and its encodings.
    base: Stage,
    /// With normals, made on the first lit frame when `base` has none.
    lit: OnceLock<Stage>,
    /// The volume and transfer function, for `lit` (the samples are shared, not copied).
    volume: Volume,
    tf: TransferFunction,
    opts: ClassifyOptions,
    /// How long rayon's other threads poll for work after a frame.
    spin: Duration,
    /// Where the last shadowed frame's bands were cut, and their times.
    shadow_cuts: BandCuts,
}

/// A classified volume with its run-length encodings (per principal axis, built on first
/// use) and the last cut rendered, with the rows of the encodings it keeps, for the next
/// frame with the same cut.
struct Stage {
    cv: ClassifiedVolume,
    enc: Encodings,
    cut: Mutex<Option<Arc<Cut>>>,
}

impl Renderer {
    /// Classifies `volume` with `tf`. Pass a [`crate::NanPolicy`] or [`ClassifyOptions`]; with
    /// `shading: true` normals are computed now rather than on the first lit frame.
    pub fn new(
        volume: &Volume,
        tf: &TransferFunction,
        opts: impl Into<ClassifyOptions>,
    ) -> Result<Self> {
        Self::with_progress(volume, tf, opts, &|_| {})
    }

    /// Like [`Renderer::new`], reporting classification progress (fraction of slices done).
    pub fn with_progress(
        volume: &Volume,
        tf: &TransferFunction,
        opts: impl Into<ClassifyOptions>,
        progress: &(dyn Fn(f64) + Sync),
    ) -> Result<Self> {
        let opts = opts.into();
        Ok(Renderer {
            base: Stage::new(ClassifiedVolume::with_progress(volume, tf, opts, progress)?),
            lit: OnceLock::new(),
            volume: volume.clone(),
            tf: tf.clone(),
            opts,
            spin: Duration::ZERO,
            shadow_cuts: BandCuts::default(),
        })
    }

    /// Classifies the same volume again for a new transfer function (fast: only blocks that
    /// can be non-transparent are revisited; see [`ClassifiedVolume::reclassify`]). The
    /// run-length encodings are rebuilt on next use.
    pub fn set_transfer_function(&mut self, tf: &TransferFunction) -> Result<()> {
        self.base.cv.reclassify(tf)?;
        self.base.enc = Encodings::new();
        self.base.cut = Mutex::new(None);
        self.tf = tf.clone();
        if let Some(mut lit) = self.lit.take() {
            lit.cv.reclassify(tf)?;
            self.lit = OnceLock::from(Stage::new(lit.cv));
        }
        Ok(())
    }

    /// The classification and encodings a render under `settings` uses: with normals when
    /// it is lit (made now if the renderer has none yet).
    fn stage(&self, settings: &RenderSettings) -> Result<&Stage> {
        let lit = settings.lighting.is_some() && settings.mode == Mode::Composite;
        if !lit || self.base.cv.has_normals() {
            return Ok(&self.base);
        }
        if let Some(s) = self.lit.get() {
            return Ok(s);
        }
        let opts = ClassifyOptions {
            shading: true,
            ..self.opts
        };
        let cv = ClassifiedVolume::new(&self.volume, &self.tf, opts)?;
        // Another thread may have made it meanwhile: either is the same.
        let _ = self.lit.set(Stage::new(cv));
        Ok(self.lit.get().expect("set above"))
    }

    /// The classified volume (the one the renderer was built with).
    pub fn classified(&self) -> &ClassifiedVolume {
        &self.base.cv
    }

    /// Keeps rayon's other threads polling for work (busy-waiting) for `time` after each
    /// frame, so that a stream of frames does not wait for sleeping threads to wake (see
    /// [`warm`]; [`warm::SPIN`] is what the CLI uses). Zero, the default, lets them sleep
    /// as soon as rayon does.
    pub fn set_thread_spin(&mut self, time: Duration) {
        self.spin = time;
    }

    #[doc(hidden)]
    /// The run-length encodings built so far (per principal axis, on first use).
    pub fn encodings(&self) -> &Encodings {
        &self.base.enc
    }

    /// Bytes held by the classified volumes and the encodings built so far (not the samples
    /// shared with the volume).
    pub fn memory_bytes(&self) -> usize {
        [Some(&self.base), self.lit.get()]
            .into_iter()
            .flatten()
            .map(|s| s.cv.memory_bytes() + s.enc.bytes())
            .sum()
    }

    /// Bytes held by the encodings built so far (a part of [`Renderer::memory_bytes`]).
    pub fn encoding_bytes(&self) -> usize {
        [Some(&self.base), self.lit.get()]
            .into_iter()
            .flatten()
            .map(|s| s.enc.bytes())
            .sum()
    }

    /// Factorises `view` for this volume.
    pub fn factorize(&self, view: &View) -> Result<Factorization> {
        Factorization::new(view, self.base.cv.dims(), self.base.cv.spacing())
    }

    /// Composites the intermediate image of `view` (before the warp); supersampled when the
    /// settings ask for it (warp it with [`Factorization::supersampled_warp`]).
    pub fn intermediate(
        &self,
        f: &Factorization,
        settings: &RenderSettings,
    ) -> Result<IntermediateImage> {
        self.intermediate_cancellable(f, settings, None)
    }

    /// [`Renderer::intermediate`], abandoned (part empty) once `cancel` is set.
    fn intermediate_cancellable(
        &self,
        f: &Factorization,
        settings: &RenderSettings,
        cancel: Option<&AtomicBool>,
    ) -> Result<IntermediateImage> {
        settings.validate_shear_warp()?;
        check_intermediate(
            [f.inter_size[0] as u64 + 3, f.inter_size[1] as u64 + 3],
            settings,
            || {
                format!(
                    "the {}x{} intermediate image",
                    f.inter_size[0], f.inter_size[1]
                )
            },
        )?;
        let st = self.stage(settings)?;
        let sample_normals = settings.sample_normals && settings.lighting.is_some();
        if settings.preintegrated {
            let shade = shade_table_for(&st.cv, f.rotation, settings)?;
            if sample_normals {
                check_gradient_memory(&st.cv, settings)?;
            }
            let planes = settings.slice_samples.max(1);
            let clip = settings.clip.voxels(st.cv.dims(), st.cv.spacing())?;
            return Ok(composite_preintegrated_supersampled(
                &st.cv,
                f,
                &PreParams {
                    length: f.sample_ratio / planes as f64,
                    shade: shade.as_ref().map_or(&[][..], |s| s.entries()),
                    depth_cue: settings.depth_cue,
                    max_opacity: settings.max_opacity,
                    clip: clip.as_ref(),
                    planes,
                    sample_normals,
                    runs: st.enc.segments(&st.cv, f.axis),
                },
                settings.supersample,
            ));
        }
        if settings.mode == Mode::Composite {
            st.check_rle_memory(f.axis, settings)?;
        }
        if let (Some(sh), Some(lighting)) = (&settings.shadows, &settings.lighting) {
            return self.shadowed(st, f, settings, sh, lighting);
        }
        // Planes between the slices shorten the distance between samples along a ray.
        let zs = settings.slice_samples.max(1);
        let table = st.cv.view_table(settings.mode, f.sample_ratio / zs as f64);
        let shade = shade_table_for(&st.cv, f.rotation, settings)?;
        let clip = st.cut_for(settings)?;
        Ok(composite_supersampled(
            &st.cv,
            &st.enc,
            f,
            &CompositeParams {
                mode: settings.mode,
                interp: settings.interp,
                table: &table,
                shade: shade.as_ref(),
                depth_cue: settings.depth_cue,
                max_opacity: settings.max_opacity,
                slice_samples: zs,
                clip: clip.as_deref(),
                cancel,
            },
            settings.supersample,
        ))
    }

    /// [`Renderer::intermediate`] with one-pass shadows.
    fn shadowed(
        &self,
        st: &Stage,
        f: &Factorization,
        settings: &RenderSettings,
        sh: &Shadows,
        lighting: &Lighting,
    ) -> Result<IntermediateImage> {
        require_normals(&st.cv)?;
        let light = f.light_shear(lighting.lights[sh.light].direction, st.cv.spacing())?;
        // A row of the buffer: its columns and one either side, grey-and-opacity pixels.
        let buffer = (light.size[0] as u64 + 2) * light.size[1] as u64 * 8;
        if buffer > settings.max_memory {
            return Err(Error::TooLarge {
                what: format!("the {}x{} shadow buffer", light.size[0], light.size[1]),
                need: buffer,
                limit: settings.max_memory,
            });
        }
        // Planes between the slices shorten the distance between samples along a ray.
        let zs = settings.slice_samples.max(1);
        let table = st.cv.view_table(settings.mode, f.sample_ratio / zs as f64);
        let light_table = st.cv.view_table(settings.mode, light.sample_ratio);
        let shading = ShadowShading::new(lighting, sh.light, f.rotation);
        let clip = st.cut_for(settings)?;
        Ok(composite_shadowed_supersampled(
            &st.cv,
            &st.enc,
            f,
            &ShadowParams {
                table: &table,
                light_table: &light_table,
                shading: &shading,
                light: &light,
                bias: sh.bias,
                planes: zs,
                depth_cue: settings.depth_cue,
                max_opacity: settings.max_opacity,
                clip: clip.as_deref(),
                avx2: crate::cpu::avx2(),
                cuts: &self.shadow_cuts,
            },
            settings.supersample,
        ))
    }

    /// The shading table for this view, if the settings light it (none for the intensity
    /// modes, which are never shaded).
    #[doc(hidden)]
    pub fn shade_table(
        &self,
        f: &Factorization,
        settings: &RenderSettings,
    ) -> Result<Option<ShadeTable>> {
        shade_table_for(&self.stage(settings)?.cv, f.rotation, settings)
    }

    /// Renders `view` into a final image.
    ///
    /// With [`Renderer::set_thread_spin`] and more than one thread in rayon's pool, the pool's
    /// other threads busy-wait for work from the start of a frame until that long after its
    /// end, so that the next parallel stage, or the next frame's, does not wait for a sleeping
    /// thread to be woken (see [`warm`]).
    pub fn render(&self, view: &View, settings: &RenderSettings) -> Result<Image> {
        self.render_as(view, settings)
    }

    /// [`Renderer::render`] into pixels of type `P` ([`FinalPixel`]), each converted as the
    /// warp makes it: e.g. `u8` for an 8-bit grey PNG, which then needs no float image. The
    /// pixels are those of [`Image::convert`] on [`Renderer::render`]'s image.
    pub fn render_as<P: FinalPixel>(
        &self,
        view: &View,
        settings: &RenderSettings,
    ) -> Result<Image<P>> {
        warm::touch(self.spin);
        let img = self.render_frame(view, settings, None);
        warm::touch(self.spin);
        img.map(|i| i.expect("a frame without a cancel flag is never abandoned"))
    }

    /// [`Renderer::render_as`] for a frame that another thread may stop wanting (an
    /// interactive viewer's refinement, once the view moves on): `None` when `cancel` was set
    /// before the frame was done. Composite mode stops within a band of scanlines, the
    /// intensity modes at the next supersampling phase; shadowed and pre-integrated frames
    /// are finished first. An abandoned frame is never warped.
    pub fn render_cancellable<P: FinalPixel>(
        &self,
        view: &View,
        settings: &RenderSettings,
        cancel: &AtomicBool,
    ) -> Result<Option<Image<P>>> {
        warm::touch(self.spin);
        let img = self.render_frame(view, settings, Some(cancel));
        warm::touch(self.spin);
        img
    }

    fn render_frame<P: FinalPixel>(
        &self,
        view: &View,
        settings: &RenderSettings,
        cancel: Option<&AtomicBool>,
    ) -> Result<Option<Image<P>>> {
        let px = std::mem::size_of::<P>() as u64;
        let out = (view.width() as u64 * view.height() as u64).saturating_mul(px);
        if out > settings.max_memory {
            return Err(Error::TooLarge {
                what: format!("the {}x{} image", view.width(), view.height()),
                need: out,
                limit: settings.max_memory,
            });
        }
        if view.perspective().is_some() {
            return self.render_perspective(view, settings, cancel);
        }
        let f = self.factorize(view)?;
        let inter = self.intermediate_cancellable(&f, settings, cancel)?;
        if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Ok(None);
        }
        Ok(Some(warp_as(
            &inter,
            &f.supersampled_warp(inter.sampling.0, inter.sampling.1),
            view.width(),
            view.height(),
            settings.background,
        )))
    }

    /// A perspective frame: factorised with [`PerspectiveFactorization`], composited by
    /// [`composite_perspective`], warped by its projective map.
    fn render_perspective<P: FinalPixel>(
        &self,
        view: &View,
        settings: &RenderSettings,
        cancel: Option<&AtomicBool>,
    ) -> Result<Option<Image<P>>> {
        settings.validate_perspective()?;
        let (dims, spacing) = (self.base.cv.dims(), self.base.cv.spacing());
        let f = PerspectiveFactorization::new(view, dims, spacing)?;
        let ss = settings.supersample as u64;
        check_intermediate(f.inter_size.map(|n| n as u64), settings, || {
            format!(
                "the {}x{} intermediate image of the perspective view (the eye near the \
                 volume magnifies its nearest slices)",
                f.inter_size[0] as u64 * ss,
                f.inter_size[1] as u64 * ss
            )
        })?;
        let st = self.stage(settings)?;
        st.check_rle_memory(f.axis, settings)?;
        let rle = st.enc.axis(&st.cv, f.axis);
        // Opacity-correction tables a ratio step apart of at most 1/500 of the ratio (an
        // error in the optical depth of at most 0.1%), at most 32 of them.
        let [lo, hi] = f.ratio_sq_range();
        let steps = ((hi.sqrt() / lo.sqrt() - 1.0) * 500.0)
            .ceil()
            .clamp(0.0, 31.0) as usize;
        let ratios: Vec<f64> = (0..=steps)
            .map(|t| {
                let r2 = if steps == 0 {
                    lo
                } else {
                    lo + (hi - lo) * t as f64 / steps as f64
                };
                r2.sqrt()
            })
            .collect();
        // One flat array, the tables one after another: a voxel's entry is one index away.
        let tables = st.cv.view_tables(settings.mode, &ratios);
        let shade = shade_table_for(&st.cv, f.rotation, settings)?;
        let inter = composite_perspective(
            rle,
            &f,
            &PerspectiveParams {
                tables: &tables,
                n_tables: ratios.len(),
                ratio_sq: [lo, hi],
                shade: match (&shade, st.cv.is_grey()) {
                    (None, false) => Shade::None,
                    (None, true) => Shade::NoneGrey,
                    (Some(s), grey) => match s.grey_entries() {
                        Some(g) if grey => Shade::Grey(g),
                        _ => Shade::Rgba(s.entries()),
                    },
                },
                depth_cue: settings.depth_cue,
                max_opacity: settings.max_opacity,
                supersample: settings.supersample,
                cancel,
            },
        );
        if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Ok(None);
        }
        let r = 1.0 / inter.sampling.0 as f64;
        let m = f.warp * DMat3::from_diagonal(DVec3::new(r, r, 1.0));
        Ok(Some(warp_projective(
            &inter,
            &m,
            (view.width(), view.height()),
            settings.background,
        )))
    }

    /// Ray-casts `view` with the same classification, shading and settings (the reference
    /// renderer; see [`crate::raycast`]).
    pub fn raycast(
        &self,
        view: &View,
        settings: &RenderSettings,
        rc: &RayCastSettings,
    ) -> Result<Image> {
        raycast(&self.stage(settings)?.cv, view, settings, rc)
    }

    /// Builds the run-length encodings the given views will use (normally built on first use),
    /// so that rendering them is not charged for it, within `settings.max_memory`. Returns the
    /// axes built. With shadows, also checks that the shadow light crosses every view's
    /// slices as one-pass shadows need, so that a sequence of frames fails before its first.
    pub fn prepare(&self, views: &[View], settings: &RenderSettings) -> Result<Vec<usize>> {
        self.prepare_with_progress(views, settings, &|_| {})
    }

    /// [`Renderer::prepare`], reporting the fraction of the encodings built to `progress`
    /// (from any thread).
    pub fn prepare_with_progress(
        &self,
        views: &[View],
        settings: &RenderSettings,
        progress: &(dyn Fn(f64) + Sync),
    ) -> Result<Vec<usize>> {
        settings.validate()?;
        let st = self.stage(settings)?;
        // The axes first (every view checked before anything is built), then their
        // encodings.
        let mut axes = Vec::new();
        for v in views {
            let a = if v.perspective().is_some() {
                settings.validate_perspective()?;
                PerspectiveFactorization::new(v, st.cv.dims(), st.cv.spacing())?.axis
            } else {
                let f = self.factorize(v)?;
                if let (Some(sh), Some(l)) = (&settings.shadows, &settings.lighting) {
                    f.light_shear(l.lights[sh.light].direction, st.cv.spacing())?;
                }
                f.axis
            };
            if !axes.contains(&a) {
                st.check_rle_memory(a, settings)?;
                axes.push(a);
            }
        }
        let n = axes.len() as f64;
        for (i, &a) in axes.iter().enumerate() {
            st.enc
                .axis_with_progress(&st.cv, a, &|f| progress((i as f64 + f) / n));
        }
        axes.sort_unstable();
        Ok(axes)
    }

    /// Bytes the run-length encoding of principal axis `axis` is expected to take, counted
    /// before it is built ([`ClassifiedVolume::composite_runs`]: one pass over the occupied
    /// blocks): per non-transparent voxel a class (and normal) and a row tap, per run a span
    /// and a pair run, per row and row pair their starts. Within 15% of what is built on the
    /// test volumes (`tests/render.rs`).
    pub fn encoding_estimate(&self, axis: usize) -> u64 {
        self.base.encoding_estimate(axis)
    }

    /// Renders several views, reporting progress after each.
    pub fn render_all(
        &self,
        views: &[View],
        settings: &RenderSettings,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Vec<Image>> {
        let total = views.len() as u64;
        views
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let img = self.render(v, settings)?;
                progress(Progress {
                    stage: "render",
                    done: i as u64 + 1,
                    total,
                });
                Ok(img)
            })
            .collect()
    }
}

impl Stage {
    fn new(cv: ClassifiedVolume) -> Stage {
        Stage {
            cv,
            enc: Encodings::new(),
            cut: Mutex::new(None),
        }
    }

    /// The settings' cut for this volume: the last one rendered when it is the same (so that
    /// the rows it keeps are not found again), else a new one.
    fn cut_for(&self, settings: &RenderSettings) -> Result<Option<Arc<Cut>>> {
        let Some(vc) = settings.clip.voxels(self.cv.dims(), self.cv.spacing())? else {
            return Ok(None);
        };
        let mut last = self.cut.lock().unwrap_or_else(|e| e.into_inner());
        match &*last {
            Some(c) if *c.voxels() == vc => Ok(Some(c.clone())),
            _ => {
                let c = Arc::new(Cut::new(vc));
                *last = Some(c.clone());
                Ok(Some(c))
            }
        }
    }

    /// The sizes (n_i, n_j, n_k) of the encoding of principal axis `axis`.
    fn encoding_dims(&self, axis: usize) -> [usize; 3] {
        let d = self.cv.dims();
        [d[(axis + 1) % 3], d[(axis + 2) % 3], d[axis]]
    }

    /// [`Renderer::encoding_estimate`].
    fn encoding_estimate(&self, axis: usize) -> u64 {
        let [ni, nj, nk] = self.encoding_dims(axis).map(|x| x as u64);
        let (voxels, runs) = self.cv.composite_runs((axis + 1) % 3);
        let per = if self.cv.has_normals() { 4 } else { 2 };
        let span = std::mem::size_of::<crate::rle::Span>() as u64;
        // (Each slice's taps begin with n_i + 1 zeros.)
        voxels * (per + 4) + runs * (span + 8) + nj * nk * 8 + (nj + 1) * nk * 4 + nk * (ni + 1) * 4
    }

    /// The worst case of the encoding of principal axis `axis`, in bytes.
    fn encoding_worst_case(&self, axis: usize) -> u64 {
        let [ni, nj, nk] = self.encoding_dims(axis).map(|x| x as u64);
        let n = ni * nj * nk;
        // At most every voxel's class (and normal); per scanline a span list and a row start,
        // and at most n_i + 1 pixels of 4-byte row taps and a row base; per slice n_i + 1
        // zero taps; per pair of neighbouring scanlines a run start and 8-byte runs (at most
        // one per span of the two rows).
        let per = if self.cv.has_normals() { 4 } else { 2 };
        let rows = nj * nk;
        n.saturating_mul(per)
            .saturating_add(rows.saturating_mul(16 + 4))
            .saturating_add(((rows + nk) * (ni + 1)).saturating_mul(4))
            .saturating_add(((nj + 1) * nk).saturating_mul(4 + 2 * 8))
    }

    /// Refuses to build the encoding of principal axis `axis` (if not built yet) when it is
    /// expected to need more than `settings.max_memory` ([`Stage::encoding_estimate`]), or
    /// when one of its slices could hold more entries than 32-bit offsets address
    /// ([`crate::rle::slice_fits`]).
    fn check_rle_memory(&self, axis: usize, settings: &RenderSettings) -> Result<()> {
        if self.enc.built().contains(&axis) {
            return Ok(());
        }
        let worst = self.encoding_worst_case(axis);
        let what = format!("the run-length encoding for principal axis {axis}");
        let n = self.encoding_dims(axis);
        if !crate::rle::slice_fits(n) {
            return Err(Error::invalid(format!(
                "{what} has slices of {} x {} voxels, more entries than 32-bit offsets \
                 address ({}); render a smaller or resampled volume",
                n[0],
                n[1],
                u32::MAX
            )));
        }
        // The worst case is cheap to compute and, when within the limit, settles it.
        if worst <= settings.max_memory {
            return Ok(());
        }
        let need = self.encoding_estimate(axis);
        if need > settings.max_memory {
            return Err(Error::TooLarge {
                what,
                need,
                limit: settings.max_memory,
            });
        }
        Ok(())
    }
}
