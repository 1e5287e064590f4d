//! Properties of the shear-warp factorisation, over thousands of random views.

mod common;
use common::Rng;
use glam::DVec4;
use shearwarp::{Axis, Factorization, View};

fn random_view(rng: &mut Rng) -> View {
    let axes = [Axis::X, Axis::Y, Axis::Z];
    let mut b = View::builder()
        .size(rng.usize(1, 2000), rng.usize(1, 2000))
        .zoom(rng.range(0.05, 20.0));
    for _ in 0..3 {
        b = b.rotate(axes[rng.usize(0, 2)], rng.range(-360.0, 360.0));
    }
    b.build().unwrap()
}

fn random_volume(rng: &mut Rng) -> ([usize; 3], [f64; 3]) {
    let dims = [rng.usize(1, 300), rng.usize(1, 300), rng.usize(1, 300)];
    let sp = [
        10f64.powf(rng.range(-1.0, 1.0)),
        10f64.powf(rng.range(-1.0, 1.0)),
        10f64.powf(rng.range(-1.0, 1.0)),
    ];
    (dims, sp)
}

#[test]
fn warp_after_shear_reproduces_the_view_projection() {
    let mut rng = Rng(0x5eed_1234_abcd_ef01);
    let mut worst: f64 = 0.0;
    for _ in 0..5000 {
        let view = random_view(&mut rng);
        let (dims, sp) = random_volume(&mut rng);
        let f = Factorization::new(&view, dims, sp).unwrap();
        for _ in 0..20 {
            let p = [
                rng.range(0.0, (dims[0] - 1) as f64),
                rng.range(0.0, (dims[1] - 1) as f64),
                rng.range(0.0, (dims[2] - 1) as f64),
            ];
            let full = f.view_matrix * DVec4::new(p[0], p[1], p[2], 1.0);
            let [u, v] = f.shear_point(p[f.perm[0]], p[f.perm[1]], p[f.perm[2]]);
            let [x, y] = f.warp_point(u, v);
            let err = ((x - full.x).abs()).max((y - full.y).abs());
            let scale = 1.0 + full.x.abs().max(full.y.abs());
            worst = worst.max(err / scale);
            assert!(
                err <= 1e-9 * scale,
                "warp∘shear misses the projection by {err} at {p:?} (dims {dims:?}, spacing {sp:?})"
            );
        }
    }
    eprintln!("worst relative error {worst:e}");
}

#[test]
fn shear_is_bounded_and_positions_fit_the_intermediate_image() {
    let mut rng = Rng(42);
    for _ in 0..5000 {
        let view = random_view(&mut rng);
        let (dims, sp) = random_volume(&mut rng);
        let f = Factorization::new(&view, dims, sp).unwrap();
        assert!(f.shear[0].abs() <= 1.0 + 1e-9 && f.shear[1].abs() <= 1.0 + 1e-9);
        // The principal axis is the largest component of the direction in voxel space.
        let d = f.direction.abs().to_array();
        assert!(d[f.axis] >= d[0].max(d[1]).max(d[2]) * (1.0 - 1e-9));
        for k in [0, f.n[2] - 1] {
            let o = f.slice_offset(k);
            assert!(o[0] >= -1e-9 && o[1] >= -1e-9, "negative offset {o:?}");
            // The last pixel a slice touches is floor(o) + n.
            assert!((o[0].floor() as usize) + f.n[0] < f.inter_size[0]);
            assert!((o[1].floor() as usize) + f.n[1] < f.inter_size[1]);
        }
        // Opacity-correction distance: at least one voxel of the slice axis.
        let sk = sp[f.axis] / sp[0].min(sp[1]).min(sp[2]);
        assert!(f.sample_ratio >= sk * (1.0 - 1e-12));
    }
}

#[test]
fn slices_run_front_to_back() {
    let mut rng = Rng(7);
    for _ in 0..2000 {
        let view = random_view(&mut rng);
        let (dims, sp) = random_volume(&mut rng);
        let f = Factorization::new(&view, dims, sp).unwrap();
        if f.n[2] < 2 {
            continue;
        }
        let order: Vec<usize> = f.slice_order().collect();
        let depth = |k: usize| {
            let mut p = [0.0; 3];
            p[f.axis] = k as f64;
            (f.view_matrix * DVec4::new(p[0], p[1], p[2], 1.0)).z
        };
        // The viewer looks along +z: the front slice has the smaller view z.
        assert!(depth(order[0]) < depth(order[order.len() - 1]));
    }
}

#[test]
fn sample_distance_grows_to_sqrt3_on_the_diagonal() {
    let axis_view = View::builder().build().unwrap();
    let f = Factorization::new(&axis_view, [32; 3], [1.0; 3]).unwrap();
    assert!((f.sample_ratio - 1.0).abs() < 1e-12);
    assert_eq!(f.shear, [0.0, 0.0]);
    // Look down the (1,1,1) diagonal: rotate so that the diagonal maps to −z.
    let diag = View::builder()
        .rotate(Axis::Y, 45.0)
        .rotate(Axis::X, 35.264389682754654)
        .build()
        .unwrap();
    let f = Factorization::new(&diag, [32; 3], [1.0; 3]).unwrap();
    assert!(
        (f.sample_ratio - 3f64.sqrt()).abs() < 1e-9,
        "ratio {}",
        f.sample_ratio
    );
    // Anisotropic voxels: slices 4 apart along z, seen head on, are 4 unit distances apart.
    let f = Factorization::new(&axis_view, [32; 3], [1.0, 1.0, 4.0]).unwrap();
    assert!((f.sample_ratio - 4.0).abs() < 1e-12);
}

#[test]
fn ties_at_45_degrees_are_broken_the_same_way() {
    let a = View::builder().rotate(Axis::Y, 45.0).build().unwrap();
    let b = View::builder().rotate(Axis::Y, -315.0).build().unwrap();
    let fa = Factorization::new(&a, [40; 3], [1.0; 3]).unwrap();
    let fb = Factorization::new(&b, [40; 3], [1.0; 3]).unwrap();
    assert_eq!(fa.axis, fb.axis);
    // Exactly at the tie the lowest axis index wins.
    let d = fa.direction.abs();
    assert!((d.x - d.z).abs() < 1e-12 * d.x.max(d.z));
    assert_eq!(fa.axis, 0);
    for _ in 0..3 {
        assert_eq!(Factorization::new(&a, [40; 3], [1.0; 3]).unwrap(), fa);
    }
}

#[test]
fn principal_axis_uses_the_spacing() {
    // 30° about y: physically closest to z, but with z voxels 10x thicker the direction in
    // voxel space is dominated by x.
    let v = View::builder().rotate(Axis::Y, 30.0).build().unwrap();
    assert_eq!(Factorization::new(&v, [64; 3], [1.0; 3]).unwrap().axis, 2);
    assert_eq!(
        Factorization::new(&v, [64, 64, 64], [1.0, 1.0, 10.0])
            .unwrap()
            .axis,
        0
    );
}
