//! A small FFI binding to VolPack 1.0b3 (Debian's libvolpack1-dev, static `libvolpack.a`),
//! used only by `cargo bench --features volpack` to time VolPack beside shearwarp in one
//! criterion group. It sets up VolPack's example scene exactly as
//! `../shared/bench/volpack/vpbench.c` does.

use std::os::raw::{c_double, c_float, c_int, c_uchar, c_uint, c_void};

#[repr(C)]
struct VpContext {
    _private: [u8; 0],
}

#[link(name = "volpack")]
#[link(name = "m")]
extern "C" {
    fn vpCreateContext() -> *mut VpContext;
    fn vpDestroyContext(vpc: *mut VpContext);
    fn vpSetVolumeSize(vpc: *mut VpContext, x: c_int, y: c_int, z: c_int) -> c_uint;
    fn vpSetVoxelSize(
        vpc: *mut VpContext,
        bytes: c_int,
        fields: c_int,
        shade: c_int,
        clsfy: c_int,
    ) -> c_uint;
    fn vpSetVoxelField(
        vpc: *mut VpContext,
        num: c_int,
        size: c_int,
        offset: c_int,
        max: c_int,
    ) -> c_uint;
    fn vpSetRawVoxels(
        vpc: *mut VpContext,
        v: *mut c_void,
        size: c_int,
        xs: c_int,
        ys: c_int,
        zs: c_int,
    ) -> c_uint;
    fn vpVolumeNormals(
        vpc: *mut VpContext,
        s: *mut c_uchar,
        len: c_int,
        sf: c_int,
        gf: c_int,
        nf: c_int,
    ) -> c_uint;
    fn vpRamp(dst: *mut c_float, stride: c_int, n: c_int, x: *mut c_int, y: *mut c_float)
        -> c_uint;
    fn vpSetClassifierTable(
        vpc: *mut VpContext,
        p: c_int,
        f: c_int,
        t: *mut c_float,
        size: c_int,
    ) -> c_uint;
    fn vpSetd(vpc: *mut VpContext, option: c_int, value: c_double) -> c_uint;
    fn vpSeti(vpc: *mut VpContext, option: c_int, value: c_int) -> c_uint;
    fn vpClassifyVolume(vpc: *mut VpContext) -> c_uint;
    fn vpSetLookupShader(
        vpc: *mut VpContext,
        ch: c_int,
        mats: c_int,
        cf: c_int,
        ct: *mut c_float,
        cts: c_int,
        wf: c_int,
        wt: *mut c_float,
        wts: c_int,
    ) -> c_uint;
    fn vpSetMaterial(
        vpc: *mut VpContext,
        m: c_int,
        p: c_int,
        side: c_int,
        r: c_double,
        g: c_double,
        b: c_double,
    ) -> c_uint;
    fn vpSetLight(
        vpc: *mut VpContext,
        l: c_int,
        p: c_int,
        a: c_double,
        b: c_double,
        c: c_double,
    ) -> c_uint;
    fn vpEnable(vpc: *mut VpContext, option: c_int, value: c_int) -> c_uint;
    fn vpSetDepthCueing(vpc: *mut VpContext, front: c_double, density: c_double) -> c_uint;
    fn vpRotate(vpc: *mut VpContext, axis: c_int, degrees: c_double) -> c_uint;
    fn vpCurrentMatrix(vpc: *mut VpContext, m: c_int) -> c_uint;
    fn vpIdentityMatrix(vpc: *mut VpContext) -> c_uint;
    fn vpWindow(
        vpc: *mut VpContext,
        t: c_int,
        l: c_double,
        r: c_double,
        b: c_double,
        tp: c_double,
        n: c_double,
        f: c_double,
    ) -> c_uint;
    fn vpSetImage(
        vpc: *mut VpContext,
        img: *mut c_uchar,
        w: c_int,
        h: c_int,
        scan: c_int,
        pix: c_int,
    ) -> c_uint;
    fn vpShadeTable(vpc: *mut VpContext) -> c_uint;
    fn vpRenderClassifiedVolume(vpc: *mut VpContext) -> c_uint;
}

const NORM_MAX: usize = 7923;
const GRAD_MAX: usize = 221;

#[repr(C)]
struct Voxel {
    normal: i16,
    density: u8,
    gradient: u8,
}

/// VolPack with its example scene classified for one volume.
pub struct VolPack {
    vpc: *mut VpContext,
    _voxels: Vec<Voxel>,
    _density: Vec<u8>,
    density_ramp: Box<[f32; 256]>,
    gradient_ramp: Box<[f32; GRAD_MAX + 1]>,
    shade_table: Box<[f32; NORM_MAX + 1]>,
    image: Vec<u8>,
}

fn ok(r: c_uint, what: &str) {
    assert_eq!(r, 0, "VolPack {what} failed with code {r}");
}

impl VolPack {
    /// Classifies an 8-bit volume (x fastest) and sets up the scene for `size`² images.
    pub fn new(density: &[u8], dims: [usize; 3], size: usize) -> VolPack {
        let n = dims[0] * dims[1] * dims[2];
        assert_eq!(density.len(), n);
        let mut v = VolPack {
            // SAFETY: vpCreateContext has no preconditions; the pointer is checked below.
            vpc: unsafe { vpCreateContext() },
            _voxels: (0..n)
                .map(|_| Voxel {
                    normal: 0,
                    density: 0,
                    gradient: 0,
                })
                .collect(),
            _density: density.to_vec(),
            density_ramp: Box::new([0.0; 256]),
            gradient_ramp: Box::new([0.0; GRAD_MAX + 1]),
            shade_table: Box::new([0.0; NORM_MAX + 1]),
            image: vec![0; size * size],
        };
        assert!(!v.vpc.is_null());
        let c = v.vpc;
        let (nx, ny, nz) = (dims[0] as c_int, dims[1] as c_int, dims[2] as c_int);
        let vs = std::mem::size_of::<Voxel>() as c_int;
        // SAFETY: `c` is a live context; every buffer handed to VolPack (voxels, density,
        // tables, image) is owned by `v`, has the size passed with it, and lives as long as the
        // context (dropped together in `Drop`), as VolPack requires.
        unsafe {
            ok(vpSetVolumeSize(c, nx, ny, nz), "volume size");
            ok(vpSetVoxelSize(c, vs, 3, 2, 2), "voxel size");
            ok(
                vpSetVoxelField(c, 0, 2, 0, NORM_MAX as c_int),
                "normal field",
            );
            ok(vpSetVoxelField(c, 1, 1, 2, 255), "density field");
            ok(
                vpSetVoxelField(c, 2, 1, 3, GRAD_MAX as c_int),
                "gradient field",
            );
            ok(
                vpSetRawVoxels(
                    c,
                    v._voxels.as_mut_ptr() as *mut c_void,
                    n as c_int * vs,
                    vs,
                    nx * vs,
                    nx * ny * vs,
                ),
                "raw voxels",
            );
            ok(
                vpVolumeNormals(c, v._density.as_mut_ptr(), n as c_int, 1, 2, 0),
                "normals",
            );
            let (mut dx, mut dy) = ([0, 24, 255], [0.0f32, 1.0, 1.0]);
            let (mut gx, mut gy) = ([0, 5, 20, 221], [0.0f32, 0.0, 1.0, 1.0]);
            ok(
                vpRamp(
                    v.density_ramp.as_mut_ptr(),
                    4,
                    3,
                    dx.as_mut_ptr(),
                    dy.as_mut_ptr(),
                ),
                "ramp",
            );
            ok(
                vpRamp(
                    v.gradient_ramp.as_mut_ptr(),
                    4,
                    4,
                    gx.as_mut_ptr(),
                    gy.as_mut_ptr(),
                ),
                "ramp",
            );
            ok(
                vpSetClassifierTable(c, 0, 1, v.density_ramp.as_mut_ptr(), 256 * 4),
                "density table",
            );
            ok(
                vpSetClassifierTable(
                    c,
                    1,
                    2,
                    v.gradient_ramp.as_mut_ptr(),
                    (GRAD_MAX as c_int + 1) * 4,
                ),
                "gradient table",
            );
            ok(vpSetd(c, 1014, 0.05), "min opacity");
            ok(vpClassifyVolume(c), "classify");
            ok(
                vpSetLookupShader(
                    c,
                    1,
                    1,
                    0,
                    v.shade_table.as_mut_ptr(),
                    (NORM_MAX as c_int + 1) * 4,
                    0,
                    std::ptr::null_mut(),
                    0,
                ),
                "shader",
            );
            let both = 3;
            ok(
                vpSetMaterial(c, 2200, 2300, both, 0.18, 0.18, 0.18),
                "ambient",
            );
            ok(
                vpSetMaterial(c, 2200, 2301, both, 0.35, 0.35, 0.35),
                "diffuse",
            );
            ok(
                vpSetMaterial(c, 2200, 2302, both, 0.39, 0.39, 0.39),
                "specular",
            );
            ok(
                vpSetMaterial(c, 2200, 2303, both, 10.0, 0.0, 0.0),
                "shininess",
            );
            ok(vpSetLight(c, 2000, 2101, 0.3, 0.3, 1.0), "light direction");
            ok(vpSetLight(c, 2000, 2100, 1.0, 1.0, 1.0), "light colour");
            ok(vpEnable(c, 2000, 1), "light");
            ok(vpSetDepthCueing(c, 1.4, 1.5), "depth cue");
            ok(vpEnable(c, 1031, 1), "depth cue");
            ok(vpSeti(c, 1038, 2601), "concat left");
            ok(vpRotate(c, 1, 130.0), "rotate");
            ok(vpRotate(c, 0, -15.0), "rotate");
            ok(vpCurrentMatrix(c, 2), "projection");
            ok(vpIdentityMatrix(c), "identity");
            ok(vpWindow(c, 2400, -0.5, 0.5, -0.5, 0.5, -0.5, 0.5), "window");
            ok(vpCurrentMatrix(c, 0), "model");
            let s = size as c_int;
            ok(vpSetImage(c, v.image.as_mut_ptr(), s, s, s, 5001), "image");
            ok(vpSetd(c, 1043, 0.95), "max ray opacity");
        }
        v
    }

    /// Renders one frame (shade table included, as in vpbench) and turns the view `step`
    /// degrees more about y for the next.
    pub fn frame(&mut self, step: f64) -> &[u8] {
        // SAFETY: the context and every buffer it points to are alive (owned by self).
        unsafe {
            ok(vpShadeTable(self.vpc), "shade table");
            ok(vpRenderClassifiedVolume(self.vpc), "render");
            ok(vpRotate(self.vpc, 1, step), "rotate");
        }
        &self.image
    }
}

impl Drop for VolPack {
    fn drop(&mut self) {
        // SAFETY: the context was created by vpCreateContext and is destroyed once, before
        // the buffers it refers to are freed (fields drop after this runs).
        unsafe { vpDestroyContext(self.vpc) }
    }
}
