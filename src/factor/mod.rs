//! The shear-warp factorisation of an orthographic view (Lacroute & Levoy 1994, §3); a
//! perspective view's is in [`PerspectiveFactorization`].
//!
//! Conventions (VolPack's exactly, so that its scenes render the same image; see
//! `shear-warp.md`): voxel (x, y, z) sits at object position `(p − n/2) · spacing / L`, where
//! `L` is the largest physical extent `n · spacing` (VolPack's prematrix: the volume fills the
//! unit cube centred at the origin, its voxel samples half a voxel off-centre), and the window
//! maps object x ∈ [−0.5, 0.5] onto pixel coordinates [0, W] with pixel centres at integers,
//! so that pixel (W/2, H/2) is the origin. The view rotates the object (each
//! rotation applied after the ones before it), and the window maps object x ∈ [−0.5, 0.5]
//! (times the zoom) across the image's smaller side. View coordinates are VolPack's as its
//! image buffer is written (row 0 first): x to the right, y down the image, z into the screen,
//! a right-handed frame in which the viewer looks along +z; the front of the view window is
//! z = −0.5 and its back z = +0.5. Rotations are VolPack's (see [`rotation`]).
//!
//! Everything here is computed in f64.

use glam::{DMat3, DMat4, DVec3, DVec4};

use crate::error::{Error, Result};
use crate::volume::Direction;

mod perspective;
pub use perspective::PerspectiveFactorization;

/// A rotation axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// The x axis.
    X,
    /// The y axis.
    Y,
    /// The z axis.
    Z,
}

impl Axis {
    /// Parses `x`, `y` or `z`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "x" => Ok(Axis::X),
            "y" => Ok(Axis::Y),
            "z" => Ok(Axis::Z),
            _ => Err(Error::invalid(format!(
                "unknown rotation axis '{s}' (x, y, z)"
            ))),
        }
    }
}

/// A view from one side of the patient: the named side faces the viewer, the head up (for
/// the superior and inferior views, the front up), the patient's left on the image's right
/// as radiology shows it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AnatomicalView {
    /// From the front.
    Anterior,
    /// From behind.
    Posterior,
    /// From the patient's left.
    Left,
    /// From the patient's right.
    Right,
    /// From above the head.
    Superior,
    /// From below the feet.
    Inferior,
}

impl AnatomicalView {
    /// Parses `anterior`, `posterior`, `left`, `right`, `superior` or `inferior`.
    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "anterior" => AnatomicalView::Anterior,
            "posterior" => AnatomicalView::Posterior,
            "left" => AnatomicalView::Left,
            "right" => AnatomicalView::Right,
            "superior" => AnatomicalView::Superior,
            "inferior" => AnatomicalView::Inferior,
            _ => {
                return Err(Error::invalid(format!(
                    "unknown view '{s}' (anterior, posterior, left, right, superior, inferior)"
                )))
            }
        })
    }

    /// The object rotation that shows this side, for a volume whose voxel axes point along
    /// `direction` in patient space (none: the stored axes are taken as RAS).
    pub fn rotation(self, direction: Option<Direction>) -> DMat3 {
        use AnatomicalView::*;
        // Into the screen, and up the image, in RAS.
        let (into, up) = match self {
            Anterior => (DVec3::NEG_Y, DVec3::Z),
            Posterior => (DVec3::Y, DVec3::Z),
            Left => (DVec3::X, DVec3::Z),
            Right => (DVec3::NEG_X, DVec3::Z),
            Superior => (DVec3::NEG_Z, DVec3::Y),
            Inferior => (DVec3::Z, DVec3::Y),
        };
        let d = direction.map_or(DMat3::IDENTITY, |d| {
            DMat3::from_cols(d[0].into(), d[1].into(), d[2].into())
        });
        // Object directions of patient ones (patient = D · object); a singular matrix keeps
        // the stored axes.
        let inv = if d.determinant().abs() > 1e-9 {
            d.inverse()
        } else {
            DMat3::IDENTITY
        };
        let z = (inv * into).normalize();
        let y = (inv * -up).normalize();
        // Orthogonal to the view direction, for a direction matrix with shear.
        let y = (y - z * y.dot(z)).normalize();
        let x = y.cross(z);
        DMat3::from_cols(x, y, z).transpose()
    }
}

/// A view: rotation of the volume, image size, zoom and pan; orthographic unless given a
/// field of view ([`ViewBuilder::perspective`]).
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    rotation: DMat3,
    width: usize,
    height: usize,
    zoom: f64,
    pan: [f64; 2],
    perspective: Option<f64>,
}

/// Builds a [`View`]: `View::builder().rotate(Axis::Y, 130.0).size(256, 256).build()`.
#[derive(Clone, Debug)]
pub struct ViewBuilder {
    rotation: DMat3,
    width: usize,
    height: usize,
    zoom: f64,
    pan: [f64; 2],
    perspective: Option<f64>,
    bad_angle: Option<f64>,
}

/// The widest field of view of a perspective view, in degrees (the eye 0.14 of the volume's
/// largest extent from its centre: inside the volume, which is refused, for most views).
pub const MAX_FIELD_OF_VIEW: f64 = 150.0;

/// The largest image side accepted.
pub const MAX_IMAGE_SIDE: usize = 16_384;

impl View {
    /// A builder starting from the identity rotation, a 256 × 256 image and zoom 1.
    pub fn builder() -> ViewBuilder {
        ViewBuilder {
            rotation: DMat3::IDENTITY,
            width: 256,
            height: 256,
            zoom: 1.0,
            pan: [0.0; 2],
            perspective: None,
            bad_angle: None,
        }
    }
    /// The object rotation (applied to object coordinates).
    pub fn rotation(&self) -> DMat3 {
        self.rotation
    }
    /// Image width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Image height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Zoom factor.
    pub fn zoom(&self) -> f64 {
        self.zoom
    }
    /// Pan: how far the volume's centre sits right of and below the image's centre, in
    /// units of the image's smaller side.
    pub fn pan(&self) -> [f64; 2] {
        self.pan
    }
    /// The field of view in degrees of a perspective view (None: orthographic); see
    /// [`ViewBuilder::perspective`].
    pub fn perspective(&self) -> Option<f64> {
        self.perspective
    }
    /// The eye's distance from the volume's centre, in units of the volume's largest extent,
    /// of a perspective view (None: orthographic).
    pub fn eye_distance(&self) -> Option<f64> {
        self.perspective
            .map(|fov| 0.5 / (fov.to_radians() / 2.0).tan())
    }
    /// The same view, orthographic.
    pub fn orthographic(&self) -> View {
        View {
            perspective: None,
            ..self.clone()
        }
    }
    /// This view rotated further by `deg` degrees about `axis` (applied after its rotations).
    pub fn rotated(&self, axis: Axis, deg: f64) -> View {
        View {
            rotation: rotation(axis, deg) * self.rotation,
            ..self.clone()
        }
    }
}

/// The rotation matrix of `deg` degrees about `axis`, as VolPack's `vpRotate` builds it: the
/// transpose of the usual right-handed rotation (so `rotation(Y, θ)` is the textbook
/// `R_y(−θ)`). With view coordinates x right, y down, z into the screen, a positive angle
/// turns the near side of the volume toward −x (about y), toward +y (about x), toward −y
/// (about z).
pub fn rotation(axis: Axis, deg: f64) -> DMat3 {
    let r = -deg.to_radians();
    match axis {
        Axis::X => DMat3::from_rotation_x(r),
        Axis::Y => DMat3::from_rotation_y(r),
        Axis::Z => DMat3::from_rotation_z(r),
    }
}

impl ViewBuilder {
    /// Rotates the volume by `deg` degrees about `axis`, after the rotations given so far.
    pub fn rotate(mut self, axis: Axis, deg: f64) -> Self {
        if !deg.is_finite() {
            self.bad_angle = Some(deg);
        } else {
            self.rotation = rotation(axis, deg) * self.rotation;
        }
        self
    }
    /// Sets an arbitrary rotation matrix (must be orthonormal).
    pub fn rotation(mut self, m: DMat3) -> Self {
        self.rotation = m;
        self
    }
    /// Image size in pixels.
    pub fn size(mut self, width: usize, height: usize) -> Self {
        self.width = width;
        self.height = height;
        self
    }
    /// Zoom factor (1 = the unit cube spans the image's smaller side).
    pub fn zoom(mut self, zoom: f64) -> Self {
        self.zoom = zoom;
        self
    }
    /// Moves the volume's centre `[right, down]` of the image's centre, in units of the
    /// image's smaller side (so that a pan keeps its place at another image size).
    pub fn pan(mut self, pan: [f64; 2]) -> Self {
        self.pan = pan;
        self
    }
    /// A perspective view: the eye looks at the volume's centre from where the image's smaller
    /// side spans `fov_deg` degrees of the plane through the centre at zoom 1 (the eye
    /// `0.5 / tan(fov/2)` of the volume's largest extent from the centre). Zoom magnifies the
    /// image about its centre and leaves the eye where it is (a narrower field); pan moves the
    /// picture as in an orthographic view. Above 0 and at most [`MAX_FIELD_OF_VIEW`].
    pub fn perspective(mut self, fov_deg: f64) -> Self {
        self.perspective = Some(fov_deg);
        self
    }
    /// Checks the parameters and builds the view.
    pub fn build(self) -> Result<View> {
        if let Some(a) = self.bad_angle {
            return Err(Error::invalid(format!(
                "rotation angle {a} is not a finite number"
            )));
        }
        if self.width == 0 || self.height == 0 {
            return Err(Error::invalid(format!(
                "image size {}x{} must be at least 1x1",
                self.width, self.height
            )));
        }
        if self.width > MAX_IMAGE_SIDE || self.height > MAX_IMAGE_SIDE {
            return Err(Error::invalid(format!(
                "image size {}x{} exceeds the maximum side of {MAX_IMAGE_SIDE}",
                self.width, self.height
            )));
        }
        if !(self.zoom.is_finite() && self.zoom > 0.0) {
            return Err(Error::invalid(format!(
                "zoom {} must be a positive number",
                self.zoom
            )));
        }
        if self.pan.iter().any(|p| !(p.is_finite() && p.abs() <= 1e3)) {
            return Err(Error::invalid(format!(
                "pan {},{} must be finite numbers of at most 1000 image sides",
                self.pan[0], self.pan[1]
            )));
        }
        if let Some(fov) = self.perspective {
            if !(fov.is_finite() && fov > 0.0 && fov <= MAX_FIELD_OF_VIEW) {
                return Err(Error::invalid(format!(
                    "field of view {fov}° must be above 0 and at most {MAX_FIELD_OF_VIEW}°"
                )));
            }
        }
        let r = self.rotation;
        let err = (r.transpose() * r - DMat3::IDENTITY).to_cols_array();
        if err.iter().any(|e| !e.is_finite() || e.abs() > 1e-9) {
            return Err(Error::invalid("view rotation is not orthonormal"));
        }
        Ok(View {
            rotation: r,
            width: self.width,
            height: self.height,
            zoom: self.zoom,
            pan: self.pan,
            perspective: self.perspective,
        })
    }
}

/// The factorised view: principal axis, shear, translation, slice order and warp.
#[derive(Clone, Debug, PartialEq)]
pub struct Factorization {
    /// The principal axis (0 = x, 1 = y, 2 = z): the slice axis k.
    pub axis: usize,
    /// The volume axes that play i, j, k: `[(c+1)%3, (c+2)%3, c]`.
    pub perm: [usize; 3],
    /// Volume size in (i, j, k).
    pub n: [usize; 3],
    /// Shear per unit k: `(s_i, s_j)`, each in [−1, 1].
    pub shear: [f64; 2],
    /// Translation `(t_i, t_j)` keeping intermediate positions non-negative.
    pub translation: [f64; 2],
    /// True when slice k = 0 is nearest the viewer (rays travel toward +k).
    pub k_increases: bool,
    /// Intermediate image size (width along i, height along j).
    pub inter_size: [usize; 2],
    /// 2D affine map from intermediate (u, v, 1) to final image (x, y, 1).
    pub warp: DMat3,
    /// Physical distance between consecutive slice samples along a ray, in units of the
    /// smallest voxel spacing (the opacity-correction exponent d / d0).
    pub sample_ratio: f64,
    /// The full view: voxel space to image space (x, y pixels; z depth in object units).
    pub view_matrix: DMat4,
    /// The viewing direction in voxel space (x, y, z), from the eye into the scene.
    pub direction: DVec3,
    /// Depth as an affine function of intermediate-image position and slice:
    /// `depth(u, v, k) = c[0]·u + c[1]·v + c[2]·k + c[3]`, where depth is 0 at the front of the
    /// view window (view z = −0.5) and 1 at its back (view z = +0.5).
    pub depth: [f64; 4],
    /// The view's object rotation (object space to eye space), for lighting.
    pub rotation: DMat3,
}

impl Factorization {
    /// Factorises `view` for a volume of `dims` voxels with `spacing`.
    pub fn new(view: &View, dims: [usize; 3], spacing: [f64; 3]) -> Result<Self> {
        if view.perspective.is_some() {
            return Err(Error::invalid(
                "a perspective view is factorised by PerspectiveFactorization (this one is orthographic)",
            ));
        }
        let m = view_matrix(view, dims, spacing);
        // Direction from the eye into the scene (view +z), in voxel space.
        let inv3 = DMat3::from_mat4(m).inverse();
        let d = inv3 * DVec3::new(0.0, 0.0, 1.0);
        if !d.is_finite() {
            return Err(Error::invalid("view matrix is singular"));
        }
        let a = d.abs().to_array();
        // Principal axis: largest |d_c|; exact and near ties (within 1e-12 relative) go to the
        // lowest axis index, so 45° views factor the same way every time.
        let max = a[0].max(a[1]).max(a[2]);
        let c = (0..3).find(|&c| a[c] >= max * (1.0 - 1e-12)).unwrap_or(2);
        let perm = [(c + 1) % 3, (c + 2) % 3, c];
        let dp = [d[perm[0]], d[perm[1]], d[perm[2]]];
        let n = [dims[perm[0]], dims[perm[1]], dims[perm[2]]];
        let si = -dp[0] / dp[2];
        let sj = -dp[1] / dp[2];
        let sp = [spacing[perm[0]], spacing[perm[1]], spacing[perm[2]]];
        let d0 = spacing[0].min(spacing[1]).min(spacing[2]);
        let ([ti, tj], inter_size, sample_ratio) = sheared_space([si, sj], n, sp, d0);
        // Shear-and-permute: voxel (x, y, z) -> (u, v, k).
        let mut p = DMat4::ZERO;
        for (row, &col) in perm.iter().enumerate() {
            let mut c4 = p.col(col);
            c4[row] = 1.0;
            *p.col_mut(col) = c4;
        }
        *p.col_mut(3) = DVec4::W;
        let s = DMat4::from_cols(
            DVec4::X,
            DVec4::Y,
            DVec4::new(si, sj, 1.0, 0.0),
            DVec4::new(ti, tj, 0.0, 1.0),
        );
        let full = m * (s * p).inverse();
        // Rows x and y of `full`, columns u, v, (k must vanish), 1.
        let warp = DMat3::from_cols(
            glam::DVec3::new(full.col(0).x, full.col(0).y, 0.0),
            glam::DVec3::new(full.col(1).x, full.col(1).y, 0.0),
            glam::DVec3::new(full.col(3).x, full.col(3).y, 1.0),
        );
        let depth = [
            full.col(0).z,
            full.col(1).z,
            full.col(2).z,
            full.col(3).z + 0.5,
        ];
        Ok(Factorization {
            axis: c,
            perm,
            n,
            shear: [si, sj],
            translation: [ti, tj],
            k_increases: dp[2] > 0.0,
            inter_size,
            warp,
            sample_ratio,
            view_matrix: m,
            direction: d,
            depth,
            rotation: view.rotation,
        })
    }

    /// Intermediate-image position of voxel (i, j, k) (in permuted coordinates).
    pub fn shear_point(&self, i: f64, j: f64, k: f64) -> [f64; 2] {
        [
            i + self.shear[0] * k + self.translation[0],
            j + self.shear[1] * k + self.translation[1],
        ]
    }

    /// Slice k's offset `(s_i·k + t_i, s_j·k + t_j)` in the intermediate image.
    pub fn slice_offset(&self, k: usize) -> [f64; 2] {
        self.shear_point(0.0, 0.0, k as f64)
    }

    /// Slice indices from front to back.
    pub fn slice_order(&self) -> Box<dyn Iterator<Item = usize>> {
        let n = self.n[2];
        if self.k_increases {
            Box::new(0..n)
        } else {
            Box::new((0..n).rev())
        }
    }

    /// The depth coefficients `[du, dv, dk, d0]` (see [`Factorization::depth`]).
    pub fn depth_coefficients(&self) -> [f64; 4] {
        self.depth
    }

    /// Depth of voxel-space point `p` (x, y, z): 0 at the front of the view window, 1 at its back.
    pub fn depth_of(&self, p: [f64; 3]) -> f64 {
        (self.view_matrix * DVec4::new(p[0], p[1], p[2], 1.0)).z + 0.5
    }

    /// Applies the warp to an intermediate-image point.
    pub fn warp_point(&self, u: f64, v: f64) -> [f64; 2] {
        let p = self.warp * DVec3::new(u, v, 1.0);
        [p.x, p.y]
    }

    /// The factorisation of sub-pixel phase `(a, b)` of an `s`-times supersampled intermediate
    /// image with a margin of `m` pixels: the same view with the intermediate image shifted so
    /// that its pixel (U, V) lies at (U − m + a/s, V − m + b/s) of this one, and `2m − 1`
    /// pixels wider and taller. Its slices keep one set of bilinear weights each; the `s²`
    /// phases interleave into the supersampled image (see
    /// [`Factorization::supersampled_warp`]). A margin of 2 leaves room for sample planes up
    /// to one slice beyond the volume's outer slices.
    pub fn phase(&self, s: usize, a: usize, b: usize, m: usize) -> Factorization {
        let m = m as f64;
        let (da, db) = (m - a as f64 / s as f64, m - b as f64 / s as f64);
        let grow = 2 * m as usize - 1;
        let mut f = self.clone();
        f.translation = [self.translation[0] + da, self.translation[1] + db];
        f.inter_size = [self.inter_size[0] + grow, self.inter_size[1] + grow];
        // depth(u, v) with u = U − da, v = V − db.
        f.depth[3] = self.depth[3] - self.depth[0] * da - self.depth[1] * db;
        f.warp = self.warp * DMat3::from_cols(DVec3::X, DVec3::Y, DVec3::new(-da, -db, 1.0));
        f
    }

    /// The warp of an `s`-times supersampled intermediate image with a margin of `m` pixels,
    /// whose pixel (X, Y) lies at (X/s − m, Y/s − m) of this factorisation's intermediate
    /// image. For `s = 1, m = 0` it is the warp itself.
    pub fn supersampled_warp(&self, s: usize, m: usize) -> DMat3 {
        let r = 1.0 / s.max(1) as f64;
        let m = m as f64;
        self.warp
            * DMat3::from_cols(
                DVec3::new(r, 0.0, 0.0),
                DVec3::new(0.0, r, 0.0),
                DVec3::new(-m, -m, 1.0),
            )
    }

    /// True when the warp is the identity (to 1e-12): the intermediate image is the final one.
    pub fn warp_is_identity(&self) -> bool {
        is_identity(&self.warp)
    }
}

/// What a shear `s` per slice gives a volume of `n` voxels (i, j, k) of spacing `sp` (in
/// i, j, k): the translation that keeps every sheared position non-negative, the size of the
/// sheared image that holds all slices, and the physical distance between slices along a
/// sheared ray in units of `d0`.
fn sheared_space(s: [f64; 2], n: [usize; 3], sp: [f64; 3], d0: f64) -> ([f64; 2], [usize; 2], f64) {
    let nk1 = (n[2] - 1) as f64;
    let t = s.map(|x| if x >= 0.0 { 0.0 } else { -x * nk1 });
    let size = [
        n[0] + (s[0].abs() * nk1).ceil() as usize + 1,
        n[1] + (s[1].abs() * nk1).ceil() as usize + 1,
    ];
    let dist = ((s[0] * sp[0]).powi(2) + (s[1] * sp[1]).powi(2) + sp[2].powi(2)).sqrt();
    (t, size, dist / d0)
}

/// The largest shear of the shadow light's rays per slice (each of i and j).
pub const MAX_LIGHT_SHEAR: f64 = 4.0;

/// A shadow light's sheared space for one-pass shadows: light rays run along k in it, as the
/// viewer's rays do in the intermediate image, so that the light's opacity is composited
/// slice by slice with one set of bilinear weights per slice, in the viewer's slice order.
#[derive(Clone, Debug, PartialEq)]
pub struct LightShear {
    /// Shear per unit k of the light's rays, `(s_i, s_j)`: voxel (i, j, k) lies at
    /// `(i + s_i·k + t_i, j + s_j·k + t_j)` of the shadow buffer.
    pub shear: [f64; 2],
    /// Translation `(t_i, t_j)` keeping shadow-buffer positions non-negative.
    pub translation: [f64; 2],
    /// The shadow buffer's size (along i, along j).
    pub size: [usize; 2],
    /// Physical distance the light travels between consecutive slices, in units of the
    /// smallest voxel spacing (the exponent of its opacity correction).
    pub sample_ratio: f64,
    /// The light's direction of travel in voxel space (x, y, z), of unit physical length
    /// in units of the smallest spacing.
    pub direction: DVec3,
}

impl LightShear {
    /// Slice k's offset in the shadow buffer.
    pub fn slice_offset(&self, k: usize) -> [f64; 2] {
        self.offset_at(k as f64)
    }

    /// The offset in the shadow buffer of the plane at position `k` along the slice axis.
    pub fn offset_at(&self, k: f64) -> [f64; 2] {
        [
            self.shear[0] * k + self.translation[0],
            self.shear[1] * k + self.translation[1],
        ]
    }
}

impl Factorization {
    /// The sheared space of a light travelling along `travel` (view coordinates, as
    /// [`crate::Light::direction`]) through a volume of voxel `spacing`. An error when the
    /// light crosses this view's slices in the other order or nearly along them (shear over
    /// [`MAX_LIGHT_SHEAR`]): a one-pass shadow buffer needs the light's slice order to be the
    /// viewer's.
    pub fn light_shear(&self, travel: [f64; 3], spacing: [f64; 3]) -> Result<LightShear> {
        let d0 = spacing[0].min(spacing[1]).min(spacing[2]);
        let obj = self.rotation.transpose() * DVec3::from(travel);
        // Physical to voxel units, scaled so that one physical unit is the smallest spacing.
        let vox = DVec3::new(obj.x / spacing[0], obj.y / spacing[1], obj.z / spacing[2]) * d0;
        let direction = vox / obj.length();
        let p = self.perm;
        let dp = [vox[p[0]], vox[p[1]], vox[p[2]]];
        let same_order = (dp[2] > 0.0) == self.k_increases && dp[2] != 0.0;
        let (si, sj) = (-dp[0] / dp[2], -dp[1] / dp[2]);
        if !(same_order && si.abs() <= MAX_LIGHT_SHEAR && sj.abs() <= MAX_LIGHT_SHEAR) {
            let axis = ["x", "y", "z"][self.axis];
            return Err(Error::invalid(format!(
                "the shadow light runs {} this view's slices (principal axis {axis}): one-pass \
                 shadows need it to cross them in the viewer's order, at most {MAX_LIGHT_SHEAR} \
                 voxels aside per slice; turn the light nearer the viewing direction",
                if same_order {
                    "nearly along"
                } else {
                    "the other way through"
                }
            )));
        }
        let sp = [spacing[p[0]], spacing[p[1]], spacing[p[2]]];
        let (translation, size, sample_ratio) = sheared_space([si, sj], self.n, sp, d0);
        Ok(LightShear {
            shear: [si, sj],
            translation,
            size,
            sample_ratio,
            direction,
        })
    }
}

/// True when the 2D affine map `m` is the identity to 1e-12 in every entry.
pub fn is_identity(m: &DMat3) -> bool {
    let a = (*m - DMat3::IDENTITY).to_cols_array();
    a.iter().all(|x| x.abs() < 1e-12)
}

/// The view matrix: voxel space (x, y, z) to image space (pixel x, pixel y, view z in object
/// units, increasing away from the viewer).
pub fn view_matrix(view: &View, dims: [usize; 3], spacing: [f64; 3]) -> DMat4 {
    let ext = (0..3)
        .map(|c| dims[c] as f64 * spacing[c])
        .fold(0.0, f64::max);
    let centre = DMat4::from_translation(-DVec3::new(
        (dims[0] as f64) / 2.0,
        (dims[1] as f64) / 2.0,
        (dims[2] as f64) / 2.0,
    ));
    let scale = DMat4::from_scale(DVec3::from(spacing) / ext);
    let rot = DMat4::from_mat3(view.rotation);
    let side = view.width.min(view.height) as f64;
    let s = side * view.zoom;
    // (No pan adds exactly 0 to the centre.)
    let (cx, cy) = (
        view.width as f64 / 2.0 + view.pan[0] * side,
        view.height as f64 / 2.0 + view.pan[1] * side,
    );
    let window = DMat4::from_cols(
        DVec4::new(s, 0.0, 0.0, 0.0),
        DVec4::new(0.0, s, 0.0, 0.0),
        DVec4::new(0.0, 0.0, 1.0, 0.0),
        DVec4::new(cx, cy, 0.0, 1.0),
    );
    window * rot * scale * centre
}

#[cfg(test)]
mod anatomical_tests {
    use super::*;

    #[test]
    fn each_named_side_faces_the_viewer_head_up() {
        use AnatomicalView::*;
        let lps: Direction = [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]];
        // A tilted orientation: 30° about x.
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        let tilted: Direction = [[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]];
        for dir in [None, Some(lps), Some(tilted)] {
            let d = dir.map_or(DMat3::IDENTITY, |d| {
                DMat3::from_cols(d[0].into(), d[1].into(), d[2].into())
            });
            for (v, into, up) in [
                (Anterior, DVec3::NEG_Y, DVec3::Z),
                (Posterior, DVec3::Y, DVec3::Z),
                (Left, DVec3::X, DVec3::Z),
                (Right, DVec3::NEG_X, DVec3::Z),
                (Superior, DVec3::NEG_Z, DVec3::Y),
                (Inferior, DVec3::Z, DVec3::Y),
            ] {
                let r = v.rotation(dir);
                // Patient directions, as object ones, land where the view needs them.
                let to_view = |p: DVec3| r * (d.inverse() * p);
                assert!((to_view(into) - DVec3::Z).length() < 1e-12, "{v:?} {dir:?}");
                assert!(
                    (to_view(up) - DVec3::NEG_Y).length() < 1e-12,
                    "{v:?} {dir:?}"
                );
                assert!((r.determinant() - 1.0).abs() < 1e-12, "{v:?}: a rotation");
            }
        }
        // From the front, the patient's left is on the image's right (x).
        let r = Anterior.rotation(None);
        assert!((r * DVec3::NEG_X - DVec3::X).length() < 1e-12);
    }
}

#[cfg(test)]
mod light_tests {
    use super::*;

    #[test]
    fn a_light_along_the_view_has_the_view_s_shear_and_distance() {
        // Anisotropic spacing and views on each principal axis, both slice orders.
        let spacing = [0.8, 1.0, 1.6];
        for (ax, deg) in [
            (Axis::Y, 20.0),
            (Axis::X, 70.0),
            (Axis::Y, 115.0),
            (Axis::Y, 250.0),
        ] {
            let v = View::builder()
                .rotate(ax, deg)
                .rotate(Axis::Z, 10.0)
                .size(64, 48)
                .build()
                .unwrap();
            let f = Factorization::new(&v, [40, 30, 20], spacing).unwrap();
            let l = f.light_shear([0.0, 0.0, 2.0], spacing).unwrap();
            for c in 0..2 {
                assert!((l.shear[c] - f.shear[c]).abs() < 1e-12, "{ax:?} {deg}");
                assert!((l.translation[c] - f.translation[c]).abs() < 1e-9);
            }
            // (Up to the rounding of a shear times the slices that lands on a whole number.)
            for c in 0..2 {
                assert!(l.size[c].abs_diff(f.inter_size[c]) <= 1, "{ax:?} {deg}");
            }
            assert!((l.sample_ratio - f.sample_ratio).abs() < 1e-12);
            let d = f.direction.normalize();
            assert!((l.direction.normalize() - d).length() < 1e-12);
            // A light the other way through the slices is refused.
            let back = f.light_shear([0.0, 0.0, -1.0], spacing);
            assert!(back.err().unwrap().to_string().contains("the other way"));
        }
    }
}
