//! Loaders: round trips for every format and sample type, and malformed inputs that must
//! give errors (never panics).

mod common;
use std::io::Write;
use std::path::{Path, PathBuf};

use shearwarp::loaders::{decode, load_raw};
use shearwarp::{
    load, save, Endian, Error, Format, LoadOptions, RawSpec, SampleType, Samples, SaveOptions,
    Volume,
};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("shearwarp-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn sample_volume(t: SampleType) -> Volume {
    let dims = [5, 4, 3];
    let n = 60;
    let samples = match t {
        SampleType::U8 => Samples::U8((0..n).map(|i| (i * 4) as u8).collect()),
        SampleType::U16 => Samples::U16((0..n).map(|i| (i * 1000 + 7) as u16).collect()),
        SampleType::I16 => Samples::I16((0..n).map(|i| (i * 97) as i16 - 1024).collect()),
        SampleType::F32 => Samples::F32((0..n).map(|i| i as f32 * 0.37 - 3.0).collect()),
    };
    Volume::new(dims, [0.5, 1.25, 2.0], samples).unwrap()
}

const TYPES: [SampleType; 4] = [
    SampleType::U8,
    SampleType::U16,
    SampleType::I16,
    SampleType::F32,
];

#[test]
fn headered_formats_round_trip_every_type_and_byte_order() {
    let dir = tmpdir("roundtrip");
    for t in TYPES {
        let v = sample_volume(t);
        for ext in ["nrrd", "nhdr", "mhd", "mha", "nii", "vti"] {
            for endian in [Endian::Little, Endian::Big] {
                for compress in [false, true] {
                    let p = dir.join(format!("v-{}-{endian:?}-{compress}.{ext}", t.name()));
                    save(&v, &p, SaveOptions { endian, compress }).unwrap();
                    let back = load(&p, &LoadOptions::default())
                        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                    assert_eq!(back, v, "{}", p.display());
                }
            }
        }
    }
}

/// An oblique orientation survives every writer that stores one: the directions read back
/// as written (to f32 precision in NIfTI), and with them the anatomical letters.
#[test]
fn orientation_round_trips_through_every_writer() {
    let dir = tmpdir("orient");
    let mut v = sample_volume(SampleType::I16);
    let (c, s) = (0.8f64, 0.6f64);
    // x to the left and a little anterior, y anterior, z inferior: LAI.
    v.set_direction(Some([[-c, s, 0.0], [s, c, 0.0], [0.0, 0.0, -1.0]]));
    let want = v.direction().unwrap();
    for ext in ["nrrd", "nhdr", "mhd", "mha", "nii", "vti"] {
        let p = dir.join(format!("o.{ext}"));
        save(&v, &p, SaveOptions::default()).unwrap();
        let (back, info) = shearwarp::load_with_info(&p, &LoadOptions::default()).unwrap();
        let got = back
            .direction()
            .unwrap_or_else(|| panic!("{ext}: no orientation read back"));
        for a in 0..3 {
            for r in 0..3 {
                assert!(
                    (got[a][r] - want[a][r]).abs() < 1e-6,
                    "{ext}: {got:?} vs {want:?}"
                );
            }
        }
        for a in 0..3 {
            assert!((back.spacing()[a] - v.spacing()[a]).abs() < 1e-6, "{ext}");
        }
        assert_eq!(back.samples(), v.samples(), "{ext}");
        assert!(
            info.notes.iter().any(|n| n.contains("LAI")),
            "{ext}: {:?}",
            info.notes
        );
    }
    // MetaImage's TransformMatrix is LPS: ITK's identity is an LPS volume.
    let mha = b"ObjectType = Image\nNDims = 3\nDimSize = 1 1 1\nTransformMatrix = 1 0 0 0 1 0 0 0 1\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n\x07";
    let m = decode(mha, Format::Mha, Path::new("i.mha")).unwrap();
    assert_eq!(
        shearwarp::anatomical_letters(&m.direction().unwrap()),
        "LPS"
    );
    let bad = b"ObjectType = Image\nNDims = 3\nDimSize = 1 1 1\nTransformMatrix = 1 0 0 1 0 0 0 0 1\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n\x07";
    let e = decode(bad, Format::Mha, Path::new("b.mha"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("not independent"), "{e}");
}

/// The spacing's unit, from NIfTI's xyzt_units, is reported.
#[test]
fn nifti_spacing_units_are_reported() {
    let v = sample_volume(SampleType::U8);
    let dir = tmpdir("units");
    let p = dir.join("u.nii");
    save(&v, &p, SaveOptions::default()).unwrap();
    let mut bytes = std::fs::read(&p).unwrap();
    for (code, word) in [
        (2u8, "millimetres"),
        (3, "microns"),
        (1, "metres"),
        (0, "does not give"),
    ] {
        bytes[123] = code | 0x08; // the time unit (seconds) must not disturb the spatial one
        std::fs::write(&p, &bytes).unwrap();
        let (_, info) = shearwarp::load_with_info(&p, &LoadOptions::default()).unwrap();
        assert!(
            info.notes.iter().any(|n| n.contains(word)),
            "{code}: {:?}",
            info.notes
        );
    }
}

/// A file whose header claims more sample bytes than the memory limit is refused from the
/// header, with the sizes named, before its (compressed) data is decoded; under the limit it
/// reads.
#[test]
fn the_memory_limit_refuses_from_the_header() {
    let dir = tmpdir("limit");
    let v = sample_volume(SampleType::U16); // 120 sample bytes
    let limited = |n: u64| LoadOptions {
        max_memory: Some(n),
        ..LoadOptions::default()
    };
    for ext in ["nrrd", "mha", "nii.gz", "vti"] {
        let p = dir.join(format!("v.{ext}"));
        save(
            &v,
            &p,
            SaveOptions {
                endian: Endian::Little,
                compress: true,
            },
        )
        .unwrap();
        let e = load(&p, &limited(119)).unwrap_err();
        assert!(
            matches!(
                e,
                Error::TooLarge {
                    need: 120,
                    limit: 119,
                    ..
                }
            ),
            "{ext}: {e}"
        );
        assert_eq!(load(&p, &limited(120)).unwrap(), v, "{ext}");
    }
    // A gzip NRRD that claims 2^40 samples is refused at once, not decompressed.
    let mut f =
        b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 1048576 1048576 1\nencoding: gzip\n\n"
            .to_vec();
    f.extend(gz(&[0u8; 64]));
    let p = dir.join("huge.nrrd");
    std::fs::write(&p, f).unwrap();
    let e = load(&p, &limited(1 << 30)).unwrap_err();
    assert!(
        matches!(e, Error::TooLarge { need, .. } if need == 1 << 40),
        "{e}"
    );
    // A raw file too, from its given dimensions, before it is read.
    let p = dir.join("v.raw");
    std::fs::write(
        &p,
        shearwarp::loaders::encode_samples(v.samples(), Endian::Big),
    )
    .unwrap();
    let raw = |n: u64| LoadOptions {
        raw: Some(RawSpec {
            dims: v.dims(),
            sample_type: SampleType::U16,
            endian: Endian::Big,
            header_bytes: 0,
        }),
        ..limited(n)
    };
    let e = load(&p, &raw(119)).unwrap_err();
    assert!(
        matches!(
            e,
            Error::TooLarge {
                need: 120,
                limit: 119,
                ..
            }
        ),
        "raw: {e}"
    );
    assert_eq!(load(&p, &raw(120)).unwrap().samples(), v.samples(), "raw");
}

/// A NIfTI file written here, field by field from the specification (a second route to the
/// format, independent of the library's writer): NIfTI-1 or -2, either byte order, the given
/// datatype, `dims` (4D when the fourth is above 1), pixdim, scl_slope and scl_inter, and the
/// samples' bytes (in that byte order). A pair returns the header and the data apart.
#[allow(clippy::too_many_arguments)]
fn nifti_file(
    v2: bool,
    little: bool,
    (datatype, bitpix): (i16, i16),
    dims: [i64; 4],
    pixdim: [f64; 3],
    (slope, inter): (f64, f64),
    data: &[u8],
    pair: bool,
) -> (Vec<u8>, Vec<u8>) {
    let size = if v2 { 540 } else { 348 };
    let offset = if pair {
        0
    } else if v2 {
        544
    } else {
        352
    };
    let mut h = vec![0u8; if pair { size } else { offset }];
    let mut put = |o: usize, mut b: Vec<u8>| {
        if !little {
            b.reverse();
        }
        h[o..o + b.len()].copy_from_slice(&b);
    };
    let ndim = if dims[3] > 1 { 4 } else { 3 };
    put(0, (size as i32).to_le_bytes().to_vec());
    let dim = [ndim, dims[0], dims[1], dims[2], dims[3], 1, 1, 1];
    let pix = [1.0, pixdim[0], pixdim[1], pixdim[2], 1.0, 1.0, 1.0, 1.0];
    if v2 {
        put(12, datatype.to_le_bytes().to_vec());
        put(14, bitpix.to_le_bytes().to_vec());
        for i in 0..8 {
            put(16 + 8 * i, dim[i].to_le_bytes().to_vec());
            put(104 + 8 * i, pix[i].to_le_bytes().to_vec());
        }
        put(168, (offset as i64).to_le_bytes().to_vec());
        put(176, slope.to_le_bytes().to_vec());
        put(184, inter.to_le_bytes().to_vec());
    } else {
        for i in 0..8 {
            put(40 + 2 * i, (dim[i] as i16).to_le_bytes().to_vec());
            put(76 + 4 * i, (pix[i] as f32).to_le_bytes().to_vec());
        }
        put(70, datatype.to_le_bytes().to_vec());
        put(72, bitpix.to_le_bytes().to_vec());
        put(108, (offset as f32).to_le_bytes().to_vec());
        put(112, (slope as f32).to_le_bytes().to_vec());
        put(116, (inter as f32).to_le_bytes().to_vec());
    }
    let magic: &[u8] = match (v2, pair) {
        (false, false) => b"n+1\0",
        (false, true) => b"ni1\0",
        (true, false) => b"n+2\0",
        (true, true) => b"ni2\0",
    };
    let at = if v2 { 4 } else { 344 };
    h[at..at + magic.len()].copy_from_slice(magic);
    if pair {
        (h, data.to_vec())
    } else {
        h.extend_from_slice(data);
        (h, Vec::new())
    }
}

#[test]
fn nifti_files_read_as_their_samples_say() {
    let dir = tmpdir("nifti");
    let dims = [4i64, 3, 2];
    let n = 24;
    // (datatype, bitpix, bytes of value i in little-endian order, the value read)
    type Case = (i16, i16, fn(i64) -> Vec<u8>, fn(i64) -> f64);
    let cases: [Case; 8] = [
        (2, 8, |i| vec![(i * 5) as u8], |i| (i * 5) as f64),
        (
            256,
            8,
            |i| vec![(i * 2 - 60) as i8 as u8],
            |i| (i * 2 - 60) as f64,
        ),
        (
            512,
            16,
            |i| ((i * 1300) as u16).to_le_bytes().to_vec(),
            |i| (i * 1300) as f64,
        ),
        (
            4,
            16,
            |i| ((i * 97 - 1024) as i16).to_le_bytes().to_vec(),
            |i| (i * 97 - 1024) as f64,
        ),
        (
            768,
            32,
            |i| ((i * 3) as u32).to_le_bytes().to_vec(),
            |i| (i * 3) as f64,
        ),
        (
            8,
            32,
            |i| ((i * 100_000 - 7) as i32).to_le_bytes().to_vec(),
            |i| (i * 100_000 - 7) as f64,
        ),
        (
            16,
            32,
            |i| (i as f32 * 0.25 - 2.0).to_le_bytes().to_vec(),
            |i| i as f64 * 0.25 - 2.0,
        ),
        (
            64,
            64,
            |i| (i as f64 * 1e-3).to_le_bytes().to_vec(),
            |i| (i as f64 * 1e-3) as f32 as f64,
        ),
    ];
    let value = |s: &Samples, i: usize| -> f64 {
        match s {
            Samples::U8(v) => v[i] as f64,
            Samples::U16(v) => v[i] as f64,
            Samples::I16(v) => v[i] as f64,
            Samples::F32(v) => v[i] as f64,
        }
    };
    let mut checked = 0;
    for (dt, bits, enc, val) in cases {
        for v2 in [false, true] {
            for little in [true, false] {
                for pair in [false, true] {
                    // Two volumes (4D): only the first is read.
                    let mut data = Vec::new();
                    for i in 0..2 * n {
                        let mut b = enc(i as i64);
                        if !little {
                            b.reverse();
                        }
                        data.extend(b);
                    }
                    let (h, img) = nifti_file(
                        v2,
                        little,
                        (dt, bits),
                        [dims[0], dims[1], dims[2], 2],
                        [0.8, 1.0, 2.5],
                        (0.0, 0.0),
                        &data,
                        pair,
                    );
                    let name = format!("d{dt}-{v2}-{little}-{pair}");
                    let p = if pair {
                        std::fs::write(dir.join(format!("{name}.img")), &img).unwrap();
                        dir.join(format!("{name}.hdr"))
                    } else {
                        dir.join(format!("{name}.nii"))
                    };
                    std::fs::write(&p, &h).unwrap();
                    let v =
                        load(&p, &LoadOptions::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
                    assert_eq!(v.dims(), [4, 3, 2], "{name}");
                    // NIfTI-1 stores pixdim as f32, NIfTI-2 as f64.
                    let want = if v2 { 0.8 } else { 0.8f32 as f64 };
                    assert_eq!(v.spacing(), [want, 1.0, 2.5], "{name}");
                    for i in 0..n {
                        assert_eq!(value(v.samples(), i), val(i as i64), "{name} voxel {i}");
                    }
                    // What `info` prints: the format, the conversion, the frame.
                    let (_, info) = shearwarp::load_with_info(&p, &LoadOptions::default()).unwrap();
                    assert_eq!(info.format, Some(Format::Nifti), "{name}");
                    let notes = info.notes.join("; ");
                    let stored = match dt {
                        2 => "u8",
                        256 => "i8",
                        512 => "u16",
                        4 => "i16",
                        768 => "u32",
                        8 => "i32",
                        16 => "f32",
                        _ => "f64",
                    };
                    let read = v.sample_type().name();
                    assert_eq!(
                        notes.contains(&format!("stored as {stored}, read as {read}")),
                        stored != read,
                        "{name}: {notes}"
                    );
                    assert!(
                        notes.contains(&format!("NIfTI-{}", if v2 { 2 } else { 1 })),
                        "{notes}"
                    );
                    assert!(notes.contains("volume 0 of 2"), "{name}: {notes}");
                    // The second volume of the 4D file, and one past the last.
                    let frame = |t| LoadOptions {
                        frame: Some(t),
                        ..LoadOptions::default()
                    };
                    let second = load(&p, &frame(1)).unwrap_or_else(|e| panic!("{name}: {e}"));
                    for i in 0..n {
                        let want = val((n + i) as i64);
                        assert_eq!(value(second.samples(), i), want, "{name} frame 1 voxel {i}");
                    }
                    let e = load(&p, &frame(2)).unwrap_err().to_string();
                    assert!(e.contains("holds 2 volume(s)"), "{name}: {e}");
                    checked += 1;
                }
            }
        }
    }
    assert_eq!(checked, 64);
    // Types the renderer does not store become i16 or u16 when every value fits, else f32.
    let read = |dt: i16, bits: i16, data: Vec<u8>, scl: (f64, f64)| {
        let (h, _) = nifti_file(
            false,
            true,
            (dt, bits),
            [2, 2, 1, 1],
            [1.0; 3],
            scl,
            &data,
            false,
        );
        shearwarp::loaders::decode(&h, Format::Nifti, Path::new("t.nii")).unwrap()
    };
    let i32s = |v: [i32; 4]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    assert_eq!(
        read(8, 32, i32s([-5, 0, 7, 32767]), (0.0, 0.0)).sample_type(),
        SampleType::I16
    );
    assert_eq!(
        read(8, 32, i32s([0, 1, 2, 65535]), (0.0, 0.0)).sample_type(),
        SampleType::U16
    );
    assert_eq!(
        read(8, 32, i32s([-5, 0, 7, 70000]), (0.0, 0.0)).sample_type(),
        SampleType::F32
    );
    // scl_slope and scl_inter: a CT's u16 values with inter −1024 become HU in i16.
    let u16s: Vec<u8> = [0u16, 1024, 2000, 4095]
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    let ct = read(512, 16, u16s.clone(), (1.0, -1024.0));
    assert_eq!(
        ct.samples(),
        &Samples::I16(vec![-1024, 0, 976, 3071].into())
    );
    let half = read(512, 16, u16s, (0.5, 0.25));
    assert_eq!(
        half.samples(),
        &Samples::F32(vec![0.25, 512.25, 1000.25, 2047.75].into())
    );
}

#[test]
fn nifti_orientation_from_the_sform_or_the_qform() {
    let (base, _) = nifti_file(
        false,
        true,
        (2, 8),
        [2, 2, 2, 1],
        [1.0; 3],
        (0.0, 0.0),
        &[5; 8],
        false,
    );
    let put = |b: &mut Vec<u8>, o: usize, v: &[u8]| b[o..o + v.len()].copy_from_slice(v);
    let f32s = |v: [f32; 4]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let letters = |b: &[u8]| {
        let v = decode(b, Format::Nifti, Path::new("o.nii")).unwrap();
        v.direction().map(|d| shearwarp::anatomical_letters(&d))
    };
    assert_eq!(letters(&base), None, "no orientation");
    // sform: x and y flipped (LPS), with a spacing of 2 in the matrix.
    let mut s = base.clone();
    put(&mut s, 254, &1i16.to_le_bytes());
    put(&mut s, 280, &f32s([-2.0, 0.0, 0.0, 10.0]));
    put(&mut s, 296, &f32s([0.0, -2.0, 0.0, 0.0]));
    put(&mut s, 312, &f32s([0.0, 0.0, 2.0, 0.0]));
    assert_eq!(letters(&s).as_deref(), Some("LPS"));
    let v = decode(&s, Format::Nifti, Path::new("o.nii")).unwrap();
    assert_eq!(
        v.direction().unwrap()[0],
        [-1.0, 0.0, 0.0],
        "normalised columns"
    );
    // qform: 90° about z (voxel x to anterior, y to the patient's left); qfac −1 flips z.
    let mut q = base.clone();
    put(&mut q, 252, &1i16.to_le_bytes());
    let h = std::f32::consts::FRAC_1_SQRT_2;
    put(&mut q, 256, &f32s([0.0, 0.0, h, 0.0])[..12]);
    assert_eq!(letters(&q).as_deref(), Some("ALS"));
    put(&mut q, 76, &(-1f32).to_le_bytes());
    assert_eq!(letters(&q).as_deref(), Some("ALI"));
    // The sform wins over the qform.
    put(&mut s, 252, &1i16.to_le_bytes());
    put(&mut s, 256, &f32s([0.0, 0.0, h, 0.0])[..12]);
    assert_eq!(letters(&s).as_deref(), Some("LPS"));
}

#[test]
fn gzip_nifti_and_lying_headers() {
    let dir = tmpdir("nifti-gz");
    let v = sample_volume(SampleType::F32);
    let p = dir.join("v.nii.gz");
    save(&v, &p, SaveOptions::default()).unwrap();
    assert_eq!(
        &std::fs::read(&p).unwrap()[..2],
        &[0x1f, 0x8b],
        "gzip-compressed"
    );
    assert_eq!(load(&p, &LoadOptions::default()).unwrap(), v);
    // Recognised by content under another name.
    let q = dir.join("v.volume");
    std::fs::copy(&p, &q).unwrap();
    assert_eq!(load(&q, &LoadOptions::default()).unwrap(), v);
    // Converted types (i32; u16 scaled) read from gzip as from the file uncompressed (the
    // conversion reads the samples twice, decompressing each time), and a gzip stream that
    // ends inside the samples is refused.
    let i32s: Vec<u8> = (0..64i32)
        .flat_map(|i| (i * 1000 - 9).to_le_bytes())
        .collect();
    let u16s: Vec<u8> = (0..64u16).flat_map(|i| (i * 50).to_le_bytes()).collect();
    for ((dt, bits), data, scl) in [
        ((8, 32), &i32s, (0.0, 0.0)),
        ((512, 16), &u16s, (0.5, -3.0)),
    ] {
        let (plain, _) = nifti_file(
            false,
            true,
            (dt, bits),
            [4, 4, 4, 1],
            [1.0; 3],
            scl,
            data,
            false,
        );
        let want = decode(&plain, Format::Nifti, Path::new("t.nii")).unwrap();
        let got = decode(&gz(&plain), Format::Nifti, Path::new("t.nii.gz")).unwrap();
        assert_eq!(got, want, "datatype {dt}");
        let cut = gz(&plain[..plain.len() - 10]);
        let e = decode(&cut, Format::Nifti, Path::new("t.nii.gz"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("decompresses to"), "datatype {dt}: {e}");
    }
    // Lies: sizes past the data, a bad datatype, a header cut short.
    let (good, _) = nifti_file(
        false,
        true,
        (2, 8),
        [4, 4, 4, 1],
        [1.0; 3],
        (0.0, 0.0),
        &[7; 64],
        false,
    );
    let bad = |edit: &dyn Fn(&mut Vec<u8>), what: &str| {
        let mut b = good.clone();
        edit(&mut b);
        let e = shearwarp::loaders::decode(&b, Format::Nifti, Path::new("t.nii"))
            .unwrap_err()
            .to_string();
        assert!(e.contains(what), "{what}: {e}");
    };
    bad(
        &|b| b[42..44].copy_from_slice(&30000i16.to_le_bytes()),
        "truncated",
    );
    bad(
        &|b| b[70..72].copy_from_slice(&32i16.to_le_bytes()),
        "datatype 32",
    );
    bad(
        &|b| b[72..74].copy_from_slice(&16i16.to_le_bytes()),
        "bitpix",
    );
    bad(
        &|b| b[40..42].copy_from_slice(&9i16.to_le_bytes()),
        "dim[0]",
    );
    bad(
        &|b| b[108..112].copy_from_slice(&100f32.to_le_bytes()),
        "vox_offset",
    );
    bad(&|b| b.truncate(200), "header is 348 bytes");
    bad(&|b| b[344..348].copy_from_slice(b"abc\0"), "magic");
}

/// A `.vti` file written here from the format's description (a second route, independent of
/// the library's writer): `values` (each as little-endian bytes of `ty`'s width) in the given
/// encoding, with a second array `other` beside it, and `Scalars` naming `scalars` if given.
fn vti_file(
    ty: &str,
    values: &[Vec<u8>],
    encoding: &str,
    (header64, zlib, big): (bool, bool, bool),
    scalars: Option<&str>,
) -> Vec<u8> {
    use base64::Engine;
    let b64 = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
    let int = |v: u64| -> Vec<u8> {
        let mut b = if header64 {
            v.to_le_bytes().to_vec()
        } else {
            (v as u32).to_le_bytes().to_vec()
        };
        if big {
            b.reverse();
        }
        b
    };
    let data: Vec<u8> = values
        .iter()
        .flat_map(|v| {
            let mut v = v.clone();
            if big {
                v.reverse();
            }
            v
        })
        .collect();
    // Header and body of one array (zlib: two blocks of at most half the data).
    let (header, body) = if zlib {
        let half = data.len().div_ceil(2);
        let parts: Vec<&[u8]> = data.chunks(half).collect();
        let z: Vec<Vec<u8>> = parts
            .iter()
            .map(|p| {
                use std::io::Write;
                let mut e =
                    flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
                e.write_all(p).unwrap();
                e.finish().unwrap()
            })
            .collect();
        let mut h = int(parts.len() as u64);
        h.extend(int(half as u64));
        h.extend(int(parts.last().unwrap().len() as u64));
        for c in &z {
            h.extend(int(c.len() as u64));
        }
        (h, z.concat())
    } else {
        (int(data.len() as u64), data.clone())
    };
    let other = "<DataArray type=\"UInt8\" Name=\"other\" format=\"ascii\">".to_string()
        + &"9 ".repeat(values.len())
        + "</DataArray>";
    let (array, appended) = match encoding {
        "ascii" => {
            let nums: Vec<String> = values
                .iter()
                .map(|v| match (ty, v.len()) {
                    ("Float32", _) => f32::from_le_bytes(v[..].try_into().unwrap()).to_string(),
                    ("Float64", _) => f64::from_le_bytes(v[..].try_into().unwrap()).to_string(),
                    ("Int8", _) => (v[0] as i8).to_string(),
                    ("Int16", _) => i16::from_le_bytes(v[..].try_into().unwrap()).to_string(),
                    (_, 1) => v[0].to_string(),
                    _ => u16::from_le_bytes(v[..].try_into().unwrap()).to_string(),
                })
                .collect();
            (
                format!("format=\"ascii\">{}</DataArray>", nums.join(" ")),
                String::new(),
            )
        }
        "binary" => (
            format!(
                "format=\"binary\">\n  {}{}\n</DataArray>",
                b64(&header),
                b64(&body)
            ),
            String::new(),
        ),
        "base64" => (
            "format=\"appended\" offset=\"0\"/>".to_string(),
            format!(
                "<AppendedData encoding=\"base64\">_{}{}</AppendedData>",
                b64(&header),
                b64(&body)
            ),
        ),
        _ => (
            "format=\"appended\" offset=\"0\"/>".to_string(),
            String::new(),
        ),
    };
    let mut out = format!(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"{}\" header_type=\"{}\"{}>\n<ImageData WholeExtent=\"0 2 0 1 0 1\" Origin=\"0 0 0\" Spacing=\"0.5 1 2\">\n<Piece Extent=\"0 2 0 1 0 1\">\n<PointData{}>\n{other}\n<DataArray type=\"{ty}\" Name=\"scalars\" {array}\n</PointData>\n</Piece>\n</ImageData>\n{appended}",
        if big { "BigEndian" } else { "LittleEndian" },
        if header64 { "UInt64" } else { "UInt32" },
        if zlib { " compressor=\"vtkZLibDataCompressor\"" } else { "" },
        scalars.map(|s| format!(" Scalars=\"{s}\"")).unwrap_or_default(),
    )
    .into_bytes();
    if encoding == "raw" {
        out.extend(b"<AppendedData encoding=\"raw\">\n _");
        out.extend(&header);
        out.extend(&body);
        out.extend(b"\n</AppendedData>");
    }
    out.extend(b"\n</VTKFile>\n");
    out
}

#[test]
fn vti_files_read_as_their_samples_say() {
    let n = 12; // extent 0..2 x 0..1 x 0..1
    type Case = (&'static str, fn(usize) -> Vec<u8>, Samples);
    let idx = || 0..n;
    let cases: [Case; 6] = [
        (
            "UInt8",
            |i| vec![(i * 20) as u8],
            Samples::U8(idx().map(|i| (i * 20) as u8).collect()),
        ),
        (
            "Int8",
            |i| vec![(i as i8 * 9 - 50) as u8],
            Samples::I16(idx().map(|i| i as i16 * 9 - 50).collect()),
        ),
        (
            "UInt16",
            |i| ((i * 5000) as u16).to_le_bytes().to_vec(),
            Samples::U16(idx().map(|i| (i * 5000) as u16).collect()),
        ),
        (
            "Int16",
            |i| ((i as i16) * 300 - 1024).to_le_bytes().to_vec(),
            Samples::I16(idx().map(|i| i as i16 * 300 - 1024).collect()),
        ),
        (
            "Float32",
            |i| (i as f32 * 0.5 - 1.0).to_le_bytes().to_vec(),
            Samples::F32(idx().map(|i| i as f32 * 0.5 - 1.0).collect()),
        ),
        (
            "Float64",
            |i| (i as f64 * 0.25).to_le_bytes().to_vec(),
            Samples::F32(idx().map(|i| i as f32 * 0.25).collect()),
        ),
    ];
    let mut checked = 0;
    for (ty, enc, want) in &cases {
        let values: Vec<Vec<u8>> = (0..n).map(enc).collect();
        for encoding in ["ascii", "binary", "raw", "base64"] {
            for header64 in [false, true] {
                for zlib in [false, true] {
                    for big in [false, true] {
                        if encoding == "ascii" && (zlib || big || header64) {
                            continue;
                        }
                        let f = vti_file(
                            ty,
                            &values,
                            encoding,
                            (header64, zlib, big),
                            Some("scalars"),
                        );
                        let name =
                            format!("{ty} {encoding} header64 {header64} zlib {zlib} big {big}");
                        let v = decode(&f, Format::Vti, Path::new("t.vti"))
                            .unwrap_or_else(|e| panic!("{name}: {e}"));
                        assert_eq!(v.dims(), [3, 2, 2], "{name}");
                        assert_eq!(v.spacing(), [0.5, 1.0, 2.0], "{name}");
                        assert_eq!(v.samples(), want, "{name}");
                        checked += 1;
                    }
                }
            }
        }
    }
    assert_eq!(checked, 6 * (1 + 3 * 8));
    // The array: the one named, else the Scalars attribute's, else the first.
    let values: Vec<Vec<u8>> = (0..n).map(|i| vec![i as u8]).collect();
    let dir = tmpdir("vti");
    let p = dir.join("two.vti");
    std::fs::write(
        &p,
        vti_file("UInt8", &values, "raw", (false, false, false), None),
    )
    .unwrap();
    let first = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(
        first.samples(),
        &Samples::U8(vec![9; n].into()),
        "the first array"
    );
    let named = LoadOptions {
        array: Some("scalars".into()),
        ..LoadOptions::default()
    };
    assert_eq!(
        load(&p, &named).unwrap().samples(),
        &Samples::U8((0..n as u8).collect())
    );
    let missing = LoadOptions {
        array: Some("density".into()),
        ..LoadOptions::default()
    };
    let e = load(&p, &missing).unwrap_err().to_string();
    assert!(
        e.contains("'density'") && e.contains("other, scalars"),
        "{e}"
    );
    // Lies: a header claiming more bytes than the extent needs, a truncated block.
    let mut f = vti_file(
        "UInt16",
        &(0..n)
            .map(|i| (i as u16).to_le_bytes().to_vec())
            .collect::<Vec<_>>(),
        "raw",
        (false, false, false),
        Some("scalars"),
    );
    let tag = f.windows(13).position(|w| w == b"<AppendedData").unwrap();
    let at = tag + f[tag..].iter().position(|&b| b == b'_').unwrap();
    assert_eq!(f[at + 1], 24, "the raw header: 12 samples of 2 bytes");
    f[at + 1] = 26;
    let e = decode(&f, Format::Vti, Path::new("t.vti"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("holds 26 bytes"), "{e}");
    let z = vti_file(
        "UInt8",
        &values,
        "raw",
        (false, true, false),
        Some("scalars"),
    );
    let e = decode(&z[..z.len() - 30], Format::Vti, Path::new("t.vti"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("past the data") || e.contains("zlib") || e.contains("XML"),
        "{e}"
    );
}

/// A multi-page TIFF of `pages` slices of `w` x `h` grey samples (the test's fixture, written
/// by the tiff crate's encoder), page 0 with ImageJ's description and resolution tags.
fn tiff_stack<C: tiff::encoder::colortype::ColorType>(
    w: u32,
    h: u32,
    pages: &[Vec<C::Inner>],
    pixels_per_unit: u32,
    z_spacing: f64,
) -> Vec<u8>
where
    [C::Inner]: tiff::encoder::TiffValue,
{
    use tiff::encoder::{Rational, TiffEncoder};
    use tiff::tags::{ResolutionUnit, Tag};
    let mut out = std::io::Cursor::new(Vec::new());
    let mut enc = TiffEncoder::new(&mut out).unwrap();
    for (k, p) in pages.iter().enumerate() {
        let mut img = enc.new_image::<C>(w, h).unwrap();
        if k == 0 {
            let desc = format!(
                "ImageJ=1.54f\nimages={}\nslices={}\nunit=micron\nspacing={z_spacing}\n",
                pages.len(),
                pages.len()
            );
            img.encoder()
                .write_tag(Tag::ImageDescription, desc.as_str())
                .unwrap();
            img.resolution(
                ResolutionUnit::None,
                Rational {
                    n: pixels_per_unit,
                    d: 1,
                },
            );
        }
        img.write_data(p).unwrap();
    }
    out.into_inner()
}

#[test]
fn tiff_stacks_read_as_their_samples_say() {
    use tiff::encoder::colortype::{Gray16, Gray32Float, Gray8};
    let dir = tmpdir("tiff");
    let (w, h, n) = (5u32, 3u32, 4usize);
    let px = (w * h) as usize;
    // 8-bit, 16-bit and float pages; spacing 0.5 x 0.5 from 2 pixels per micron, 2.5 in z.
    let u8s: Vec<Vec<u8>> = (0..n)
        .map(|k| (0..px).map(|i| (i * 7 + k * 50) as u8).collect())
        .collect();
    let f = tiff_stack::<Gray8>(w, h, &u8s, 2, 2.5);
    let v = decode(&f, Format::Tiff, Path::new("s.tif")).unwrap();
    assert_eq!(v.dims(), [5, 3, 4]);
    assert_eq!(v.spacing(), [0.5, 0.5, 2.5]);
    assert_eq!(v.samples(), &Samples::U8(u8s.concat().into()));
    let u16s: Vec<Vec<u16>> = (0..n)
        .map(|k| (0..px).map(|i| (i * 3000 + k) as u16).collect())
        .collect();
    let f = tiff_stack::<Gray16>(w, h, &u16s, 4, 1.0);
    let p = dir.join("s16.tiff");
    std::fs::write(&p, &f).unwrap();
    let v = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(
        (v.samples(), v.spacing()),
        (&Samples::U16(u16s.concat().into()), [0.25, 0.25, 1.0])
    );
    let f32s: Vec<Vec<f32>> = (0..n)
        .map(|k| (0..px).map(|i| i as f32 * 0.5 - k as f32).collect())
        .collect();
    let f = tiff_stack::<Gray32Float>(w, h, &f32s, 1, 1.0);
    let q = dir.join("stack.data");
    std::fs::write(&q, &f).unwrap();
    let v = load(&q, &LoadOptions::default()).unwrap();
    assert_eq!(
        v.samples(),
        &Samples::F32(f32s.concat().into()),
        "recognised by content"
    );
    // 32-bit integer pages read as f32, and info says so; ImageJ's unit is reported.
    let u32s: Vec<Vec<u32>> = (0..n)
        .map(|k| (0..px).map(|i| (i * 100_000 + k) as u32).collect())
        .collect();
    let f = tiff_stack::<tiff::encoder::colortype::Gray32>(w, h, &u32s, 2, 2.5);
    let q = dir.join("s32.tif");
    std::fs::write(&q, &f).unwrap();
    let (v, info) = shearwarp::load_with_info(&q, &LoadOptions::default()).unwrap();
    let want: Vec<f32> = u32s.concat().iter().map(|&x| x as f32).collect();
    assert_eq!(v.samples(), &Samples::F32(want.into()));
    let notes = info.notes.join("; ");
    assert!(notes.contains("stored as u32, read as f32"), "{notes}");
    assert!(
        notes.contains("spacing in micron (ImageJ's unit=)"),
        "{notes}"
    );
    // BigTIFF (64-bit offsets), as large stacks are written.
    let mut big = std::io::Cursor::new(Vec::new());
    let mut enc = tiff::encoder::TiffEncoder::new_big(&mut big).unwrap();
    for pg in &u16s {
        enc.write_image::<Gray16>(w, h, pg).unwrap();
    }
    let v = decode(big.get_ref(), Format::Tiff, Path::new("big.tif")).unwrap();
    assert_eq!(v.samples(), &Samples::U16(u16s.concat().into()), "BigTIFF");
    // A page of another size is named.
    let mut odd = std::io::Cursor::new(Vec::new());
    let mut enc = tiff::encoder::TiffEncoder::new(&mut odd).unwrap();
    for (k, pg) in u8s.iter().enumerate() {
        let rows = if k == 2 { h - 1 } else { h };
        enc.write_image::<Gray8>(w, rows, &pg[..(w * rows) as usize])
            .unwrap();
    }
    let e = decode(odd.get_ref(), Format::Tiff, Path::new("odd.tif"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("slice 2 is 5x2"), "{e}");
    // A folder of numbered slices, TIFF and PNG mixed, in natural order (slice2 before
    // slice10): the same volume as the multi-page file.
    let slices = dir.join("slices");
    std::fs::create_dir_all(&slices).unwrap();
    for (k, pg) in u8s.iter().enumerate() {
        let num = [2, 10, 11, 100][k];
        if k % 2 == 0 {
            let one = tiff_stack::<Gray8>(w, h, std::slice::from_ref(pg), 2, 1.0);
            std::fs::write(slices.join(format!("slice{num}.tif")), one).unwrap();
        } else {
            image::GrayImage::from_raw(w, h, pg.clone())
                .unwrap()
                .save(slices.join(format!("slice{num}.png")))
                .unwrap();
        }
    }
    std::fs::write(slices.join("notes.txt"), "not a slice").unwrap();
    let v = load(&slices, &LoadOptions::default()).unwrap();
    assert_eq!(v.samples(), &Samples::U8(u8s.concat().into()));
    assert_eq!(v.spacing(), [0.5, 0.5, 1.0]);
    // A slice of another size is named with its number in the stack.
    image::GrayImage::new(w + 1, h)
        .save(slices.join("slice1000.png"))
        .unwrap();
    let e = load(&slices, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("slice 4 is 6x3"), "{e}");
}

#[test]
fn raw_and_den_round_trip() {
    let dir = tmpdir("raw");
    for t in TYPES {
        let v = sample_volume(t);
        for endian in [Endian::Little, Endian::Big] {
            let p = dir.join(format!("v-{}-{endian:?}.raw", t.name()));
            save(
                &v,
                &p,
                SaveOptions {
                    endian,
                    compress: false,
                },
            )
            .unwrap();
            let spec = RawSpec {
                dims: v.dims(),
                sample_type: t,
                endian,
                header_bytes: 0,
            };
            let back = load(
                &p,
                &LoadOptions {
                    raw: Some(spec),
                    spacing: Some(v.spacing()),
                    ..LoadOptions::default()
                },
            )
            .unwrap();
            assert_eq!(back, v);
        }
    }
    // Raw with a header to skip.
    let v = sample_volume(SampleType::U16);
    let p = dir.join("skip.bin");
    let mut bytes = vec![0xAB; 17];
    bytes.extend(shearwarp::loaders::encode_samples(
        v.samples(),
        Endian::Little,
    ));
    std::fs::write(&p, bytes).unwrap();
    let spec = RawSpec {
        dims: v.dims(),
        sample_type: SampleType::U16,
        endian: Endian::Little,
        header_bytes: 17,
    };
    assert_eq!(load_raw(&p, &spec).unwrap().samples(), v.samples());
    // .den (8-bit only).
    let mut v = sample_volume(SampleType::U8);
    v.set_spacing([1.0; 3]).unwrap();
    let p = dir.join("v.den");
    save(&v, &p, SaveOptions::default()).unwrap();
    assert_eq!(load(&p, &LoadOptions::default()).unwrap(), v);
    assert!(save(
        &sample_volume(SampleType::F32),
        &dir.join("f.den"),
        SaveOptions::default()
    )
    .is_err());
}

#[test]
fn the_shipped_den_file_reads_with_its_header_dims() {
    let v = shearwarp::demo_volume().unwrap();
    assert_eq!(v.dims(), [128, 128, 84]);
    assert_eq!(v.sample_type(), SampleType::U8);
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/brainsmall.den");
    assert_eq!(load(&p, &LoadOptions::default()).unwrap(), v);
}

#[test]
fn spacing_override_and_nrrd_space_directions() {
    let dir = tmpdir("spacing");
    let p = dir.join("sd.nrrd");
    let mut f = std::fs::File::create(&p).unwrap();
    write!(
        f,
        "NRRD0005\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nspace: left-posterior-superior\nspace directions: (0.5,0,0) (0,-0.7,0) (0,0,3)\nencoding: raw\n\n"
    )
    .unwrap();
    f.write_all(&[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    drop(f);
    let v = load(&p, &LoadOptions::default()).unwrap();
    assert_eq!(v.spacing(), [0.5, 0.7, 3.0]);
    // In LPS: axis x to the patient's left, y (negative posterior) to anterior, z superior.
    assert_eq!(
        v.direction()
            .map(|d| shearwarp::anatomical_letters(&d))
            .as_deref(),
        Some("LAS")
    );
    // Oblique directions, spaces inside the vectors: the lengths are the spacing.
    let q = dir.join("oblique.nrrd");
    let mut f = std::fs::File::create(&q).unwrap();
    write!(
        f,
        "NRRD0005\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nspace: RAS\nspace directions: (0.6, 0.8, 0) (-0.8, 0.6, 0) (0, 0, 2)\nencoding: raw\n\n"
    )
    .unwrap();
    f.write_all(&[1, 2, 3, 4, 5, 6, 7, 8]).unwrap();
    drop(f);
    let o = load(&q, &LoadOptions::default()).unwrap();
    assert_eq!(o.spacing(), [1.0, 1.0, 2.0]);
    assert_eq!(o.direction().unwrap()[1], [-0.8, 0.6, 0.0]);
    let v = load(
        &p,
        &LoadOptions {
            raw: None,
            spacing: Some([1.0, 2.0, 3.0]),
            ..LoadOptions::default()
        },
    )
    .unwrap();
    assert_eq!(v.spacing(), [1.0, 2.0, 3.0]);
}

fn gz(data: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(data).unwrap();
    e.finish().unwrap()
}

/// Each malformed input and a fragment its error message must contain.
fn malformed_cases() -> Vec<(&'static str, Format, Vec<u8>, &'static str)> {
    let nrrd = |h: &str, data: &[u8]| {
        let mut b = format!("NRRD0004\n{h}\n").into_bytes();
        b.extend_from_slice(data);
        b
    };
    let ok_h = "type: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n";
    let mha = |h: &str, data: &[u8]| {
        let mut b = h.as_bytes().to_vec();
        b.extend_from_slice(data);
        b
    };
    let mut den = shearwarp::DEMO_DEN[..62].to_vec();
    den.extend_from_slice(&[0; 100]);
    let mut den_count = shearwarp::DEMO_DEN[..62].to_vec();
    den_count[58] = 1;
    vec![
        ("nrrd-truncated", Format::Nrrd, nrrd(ok_h, &[1, 2, 3]), "truncated"),
        ("nrrd-trailing", Format::Nrrd, nrrd(ok_h, &[0; 9]), "follow"),
        ("nrrd-no-sizes", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nencoding: raw\n", &[0; 8]), "sizes"),
        ("nrrd-dim2", Format::Nrrd, nrrd("type: uchar\ndimension: 2\nsizes: 2 2\nencoding: raw\n", &[0; 4]), "dimension"),
        ("nrrd-zero", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nsizes: 2 0 2\nencoding: raw\n", &[]), "positive"),
        ("nrrd-negative", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nsizes: 2 -2 2\nencoding: raw\n", &[]), "positive"),
        ("nrrd-nonnumeric", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nsizes: 2 x 2\nencoding: raw\n", &[]), "not a number"),
        ("nrrd-overflow", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nsizes: 4294967296 4294967296 4294967296\nencoding: raw\n", &[]), "overflow"),
        ("nrrd-type", Format::Nrrd, nrrd("type: double\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n", &[]), "type"),
        ("nrrd-encoding", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: bzip2\n", &[]), "encoding"),
        ("nrrd-no-endian", Format::Nrrd, nrrd("type: short\ndimension: 3\nsizes: 2 2 2\nencoding: raw\n", &[0; 16]), "endian"),
        ("nrrd-corrupt-gzip", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: gzip\n", &[0x1f, 0x8b, 8, 0, 1, 2, 3, 4, 5, 6]), "corrupt gzip"),
        ("nrrd-gzip-too-long", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: gzip\n", &gz(&[7; 4096])), "more than"),
        ("nrrd-gzip-short", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: gzip\n", &gz(&[7; 3])), "promises"),
        ("nrrd-missing-file", Format::Nhdr, b"NRRD0004\ntype: uchar\ndimension: 3\nsizes: 2 2 2\nencoding: raw\ndata file: nowhere.raw\n".to_vec(), "nowhere.raw"),
        ("nrrd-dependent-directions", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nsizes: 2 2 2\nspace directions: (1,1,0) (2,2,0) (0,0,1)\nencoding: raw\n", &[0; 8]), "not independent"),
        ("nrrd-bad-line", Format::Nrrd, nrrd("type uchar\n", &[]), "field: value"),
        ("nrrd-magic", Format::Nrrd, b"NRRX0004\n".to_vec(), "magic"),
        ("mha-no-dims", Format::Mha, mha("NDims = 3\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n", &[0; 8]), "DimSize"),
        ("mha-type", Format::Mha, mha("NDims = 3\nDimSize = 2 2 2\nElementType = MET_DOUBLE\nElementDataFile = LOCAL\n", &[0; 64]), "ElementType"),
        ("mha-truncated", Format::Mha, mha("NDims = 3\nDimSize = 2 2 2\nElementType = MET_USHORT\nElementDataFile = LOCAL\n", &[0; 15]), "truncated"),
        ("mha-missing-file", Format::Mhd, mha("NDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\nElementDataFile = absent.raw\n", &[]), "absent.raw"),
        ("mha-zlib-corrupt", Format::Mha, mha("NDims = 3\nDimSize = 2 2 2\nElementType = MET_UCHAR\nCompressedData = True\nElementDataFile = LOCAL\n", &[1, 2, 3, 4]), "corrupt zlib"),
        ("mha-ndims", Format::Mha, mha("NDims = 2\nDimSize = 2 2\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n", &[0; 4]), "NDims"),
        ("den-short", Format::Den, shearwarp::DEMO_DEN[..40].to_vec(), "header"),
        ("den-truncated", Format::Den, den, "truncated"),
        ("den-count", Format::Den, den_count, "voxel count"),
        ("den-version", Format::Den, vec![7; 100], "version"),
    ]
}

#[test]
fn malformed_inputs_give_errors_naming_the_problem() {
    let dir = tmpdir("malformed");
    for (name, format, bytes, want) in malformed_cases() {
        let p = dir.join(format!("{name}.x"));
        let err = match decode(&bytes, format, &p) {
            Ok(_) => panic!("{name}: decoded without error"),
            Err(e) => e.to_string(),
        };
        assert!(err.contains(want), "{name}: error '{err}' lacks '{want}'");
        assert!(!err.is_empty());
    }
}

#[test]
fn raw_size_mismatch_says_by_how_much() {
    let dir = tmpdir("rawsize");
    let p = dir.join("v.raw");
    std::fs::write(&p, vec![0u8; 100]).unwrap();
    let spec = |dims| RawSpec {
        dims,
        sample_type: SampleType::U16,
        endian: Endian::Little,
        header_bytes: 0,
    };
    let e = load_raw(&p, &spec([5, 5, 3])).unwrap_err().to_string();
    assert!(e.contains("50 bytes too short"), "{e}");
    let e = load_raw(&p, &spec([4, 3, 2])).unwrap_err().to_string();
    assert!(e.contains("52 bytes too long"), "{e}");
    let e = load_raw(&p, &spec([usize::MAX, 2, 2]))
        .unwrap_err()
        .to_string();
    assert!(e.contains("overflow"), "{e}");
}

#[test]
fn unknown_formats_are_named_as_such() {
    let dir = tmpdir("unknown");
    let p = dir.join("mystery.dat");
    std::fs::write(&p, b"hello").unwrap();
    let e = load(&p, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, Error::UnknownFormat { .. }), "{e}");
    assert!(e.to_string().contains("read it as raw"), "{e}");
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    /// Valid files of each fuzzed format, as bytes, and the volume each holds (written once:
    /// the tests that use them run in parallel).
    fn valid_files() -> Vec<(Format, Vec<u8>, Volume)> {
        static FILES: std::sync::OnceLock<Vec<(Format, Vec<u8>, Volume)>> =
            std::sync::OnceLock::new();
        FILES.get_or_init(write_valid_files).clone()
    }

    fn write_valid_files() -> Vec<(Format, Vec<u8>, Volume)> {
        let mut out = Vec::new();
        let dir = tmpdir("fuzz");
        for (ext, f, compress, t) in [
            ("nrrd", Format::Nrrd, false, SampleType::U16),
            ("nrrd", Format::Nrrd, true, SampleType::U16),
            ("mha", Format::Mha, false, SampleType::U16),
            ("mha", Format::Mha, true, SampleType::U16),
            ("den", Format::Den, false, SampleType::U8),
            ("nii", Format::Nifti, false, SampleType::I16),
            ("nii", Format::Nifti, true, SampleType::F32),
            ("vti", Format::Vti, false, SampleType::U16),
            ("vti", Format::Vti, true, SampleType::I16),
        ] {
            let v = sample_volume(t);
            let p = dir.join(format!("v{compress}.{ext}"));
            save(
                &v,
                &p,
                SaveOptions {
                    endian: Endian::Big,
                    compress,
                },
            )
            .unwrap();
            out.push((f, std::fs::read(&p).unwrap(), v));
        }
        // A TIFF stack (read only: written by the test's encoder).
        let pages: Vec<Vec<u16>> = (0..3)
            .map(|k| (0..20).map(|i| (i * 100 + k) as u16).collect())
            .collect();
        let tif = tiff_stack::<tiff::encoder::colortype::Gray16>(5, 4, &pages, 1, 1.0);
        let v = Volume::new([5, 4, 3], [1.0; 3], Samples::U16(pages.concat().into())).unwrap();
        out.push((Format::Tiff, tif, v));
        #[cfg(feature = "dicom")]
        out.push(dicom_seed());
        out
    }

    /// A multi-frame DICOM file, 5 x 4 x 3 u16 (explicit VR little endian), written with
    /// dicom-rs.
    #[cfg(feature = "dicom")]
    fn dicom_seed() -> (Format, Vec<u8>, Volume) {
        use dicom_core::{DataElement, PrimitiveValue, VR};
        use dicom_dictionary_std::{tags, uids};
        use dicom_object::{FileMetaTableBuilder, InMemDicomObject};
        let values: Vec<u16> = (0..60).map(|i| i * 1000 + 7).collect();
        let us = |v: u16| PrimitiveValue::from(v);
        let obj = InMemDicomObject::from_element_iter([
            DataElement::new(tags::MODALITY, VR::CS, PrimitiveValue::from("MR")),
            DataElement::new(tags::SAMPLES_PER_PIXEL, VR::US, us(1)),
            DataElement::new(
                tags::PHOTOMETRIC_INTERPRETATION,
                VR::CS,
                PrimitiveValue::from("MONOCHROME2"),
            ),
            DataElement::new(tags::NUMBER_OF_FRAMES, VR::IS, PrimitiveValue::from("3")),
            DataElement::new(tags::ROWS, VR::US, us(4)),
            DataElement::new(tags::COLUMNS, VR::US, us(5)),
            DataElement::new(tags::BITS_ALLOCATED, VR::US, us(16)),
            DataElement::new(tags::BITS_STORED, VR::US, us(16)),
            DataElement::new(tags::HIGH_BIT, VR::US, us(15)),
            DataElement::new(tags::PIXEL_REPRESENTATION, VR::US, us(0)),
            DataElement::new(
                tags::PIXEL_DATA,
                VR::OW,
                PrimitiveValue::U16(values.clone().into()),
            ),
        ]);
        let file = obj
            .with_meta(
                FileMetaTableBuilder::new()
                    .transfer_syntax(uids::EXPLICIT_VR_LITTLE_ENDIAN)
                    .media_storage_sop_class_uid(uids::MR_IMAGE_STORAGE)
                    .media_storage_sop_instance_uid("1.2.3"),
            )
            .unwrap();
        let mut bytes = Vec::new();
        file.write_all(&mut bytes).unwrap();
        let v = Volume::new([5, 4, 3], [1.0; 3], Samples::U16(values.into())).unwrap();
        (Format::Dicom, bytes, v)
    }

    fn valid_headers() -> Vec<(Format, Vec<u8>)> {
        valid_files().into_iter().map(|(f, b, _)| (f, b)).collect()
    }

    /// The fuzzers' seeds are valid: unmutated, each decodes to the volume it was written
    /// from (so that mutating them explores near-valid input, not garbage from the start).
    #[test]
    fn the_seeds_decode_to_their_volumes() {
        for (format, bytes, v) in valid_files() {
            let got = decode(&bytes, format, Path::new("seed"))
                .unwrap_or_else(|e| panic!("{format:?}: {e}"));
            assert_eq!(got.dims(), v.dims(), "{format:?}");
            assert_eq!(got.samples(), v.samples(), "{format:?}");
        }
        let text = shearwarp::Scene::demo().to_toml();
        let scene = shearwarp::Scene::from_toml(&text, Path::new(".")).unwrap();
        assert_eq!(scene, shearwarp::Scene::demo());
        scene.settings().unwrap();
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400), f in 0usize..7) {
            let format = [Format::Nrrd, Format::Mha, Format::Den, Format::Nifti, Format::Vti, Format::Tiff, Format::Dicom][f];
            let _ = decode(&bytes, format, Path::new("fuzz"));
        }

        #[test]
        fn mutated_scene_files_never_panic(cut in 0usize..2000, flips in proptest::collection::vec((0usize..2000, 0u8..8), 0..6)) {
            let mut bytes = shearwarp::Scene::demo().to_toml().into_bytes();
            for (pos, bit) in flips {
                let i = pos % bytes.len();
                bytes[i] ^= 1 << bit;
            }
            bytes.truncate(cut.min(bytes.len()));
            let text = String::from_utf8_lossy(&bytes);
            if let Ok(s) = shearwarp::Scene::from_toml(&text, Path::new(".")) {
                // Whatever parses must build or refuse cleanly.
                let _ = s.settings();
                let _ = s.views();
            }
        }

        #[test]
        fn mutated_valid_files_never_panic(which in 0usize..1100, cut in 0usize..400, flips in proptest::collection::vec((0usize..400, 0u8..8), 0..6)) {
            let mut all = valid_headers();
            let (format, mut bytes) = all.swap_remove(which % all.len());
            for (pos, bit) in flips {
                let i = pos % bytes.len();
                bytes[i] ^= 1 << bit;
            }
            bytes.truncate(cut.min(bytes.len()));
            let _ = decode(&bytes, format, Path::new("fuzz"));
        }
    }
}

/// Detached raw data files, read straight into the samples: written here by hand (header
/// text and the samples' big-endian bytes), they read back as the samples with a byte skip,
/// with NRRD's skip −1 (the last bytes), and refuse a short file; bytes past the samples
/// are refused for MetaImage and allowed for NRRD, as each format says.
#[test]
fn detached_raw_data_files_read_straight_into_the_samples() {
    let dir = tmpdir("detached");
    let v = sample_volume(SampleType::I16);
    let bytes = shearwarp::loaders::encode_samples(v.samples(), Endian::Big);
    let nrrd = |skip: &str| {
        format!("NRRD0004\ntype: short\ndimension: 3\nsizes: 5 4 3\nendian: big\nencoding: raw\nbyte skip: {skip}\ndata file: v.raw\n\n")
    };
    let mhd = |skip: usize| {
        format!("NDims = 3\nDimSize = 5 4 3\nElementType = MET_SHORT\nBinaryDataByteOrderMSB = True\nHeaderSize = {skip}\nElementDataFile = v.raw\n")
    };
    let write = |prefix: usize, suffix: usize| {
        let mut f = vec![0xABu8; prefix];
        f.extend(&bytes);
        f.extend(vec![0xCDu8; suffix]);
        std::fs::write(dir.join("v.raw"), f).unwrap();
    };
    let (nh, mh) = (dir.join("v.nhdr"), dir.join("v.mhd"));
    let read = |p: &Path| load(p, &LoadOptions::default());
    write(7, 0);
    std::fs::write(&nh, nrrd("7")).unwrap();
    std::fs::write(&mh, mhd(7)).unwrap();
    assert_eq!(read(&nh).unwrap().samples(), v.samples());
    assert_eq!(read(&mh).unwrap().samples(), v.samples());
    std::fs::write(&nh, nrrd("-1")).unwrap();
    assert_eq!(read(&nh).unwrap().samples(), v.samples());
    // Trailing bytes: NRRD's data files may hold more; MetaImage's may not.
    write(7, 3);
    std::fs::write(&nh, nrrd("7")).unwrap();
    assert_eq!(read(&nh).unwrap().samples(), v.samples());
    let e = read(&mh).unwrap_err().to_string();
    assert!(e.contains("3 bytes follow"), "{e}");
    // A short file, and a missing one.
    write(7, 0);
    std::fs::write(&nh, nrrd("9")).unwrap();
    let e = read(&nh).unwrap_err().to_string();
    assert!(e.contains("truncated") && e.contains("2 short"), "{e}");
    std::fs::remove_file(dir.join("v.raw")).unwrap();
    let e = read(&mh).unwrap_err().to_string();
    assert!(e.contains("cannot read its data file"), "{e}");
}

/// A .hdr/.img pair reads only its frame's bytes from the .img: a short .img is refused,
/// naming how short, and a header whose volume ends past the .img's end too.
#[test]
fn a_nifti_pairs_data_file_is_read_at_its_frame_and_checked_for_length() {
    let dir = tmpdir("nifti-pair");
    let data: Vec<u8> = (0..16).collect();
    let (h, img) = nifti_file(
        false,
        true,
        (2, 8),
        [2, 2, 2, 2],
        [1.0; 3],
        (0.0, 0.0),
        &data,
        true,
    );
    let p = dir.join("v.hdr");
    std::fs::write(&p, &h).unwrap();
    std::fs::write(dir.join("v.img"), &img[..13]).unwrap();
    let frame = |t| LoadOptions {
        frame: Some(t),
        ..LoadOptions::default()
    };
    // Frame 0 (bytes 0..8) is whole; frame 1 (8..16) is 3 bytes short.
    assert_eq!(
        load(&p, &frame(0)).unwrap().samples(),
        &Samples::U8((0..8).collect())
    );
    let e = load(&p, &frame(1)).unwrap_err().to_string();
    assert!(e.contains("truncated") && e.contains("3 short"), "{e}");
    std::fs::write(dir.join("v.img"), &img[..5]).unwrap();
    let e = load(&p, &frame(1)).unwrap_err().to_string();
    assert!(e.contains("past the end"), "{e}");
}

/// Whether samples of type `t` stored in byte order `e` from byte `offset` of a mapped file
/// can be read in place on this machine (its byte order; the mapping starts on a page).
fn in_place(t: SampleType, e: Endian, offset: usize) -> bool {
    let native = t == SampleType::U8 || (e == Endian::Little) == cfg!(target_endian = "little");
    native && offset.is_multiple_of(t.size())
}

#[test]
fn files_stored_as_this_machine_stores_samples_are_read_in_place() {
    let dir = tmpdir("mapped");
    // Every file mapped, whatever its size.
    let mapped = LoadOptions {
        map_from: Some(0),
        ..LoadOptions::default()
    };
    for t in TYPES {
        let v = sample_volume(t);
        for e in [Endian::Little, Endian::Big] {
            let bytes = shearwarp::loaders::encode_samples(v.samples(), e);
            // Raw, after a header of 0 to 3 bytes (aligned or not).
            for skip in 0..4usize {
                let p = dir.join(format!("v-{}-{e:?}-{skip}.raw", t.name()));
                let mut f = vec![0x5Au8; skip];
                f.extend(&bytes);
                std::fs::write(&p, f).unwrap();
                let spec = RawSpec {
                    dims: v.dims(),
                    sample_type: t,
                    endian: e,
                    header_bytes: skip as u64,
                };
                let opts = LoadOptions {
                    raw: Some(spec.clone()),
                    ..mapped.clone()
                };
                let back = load(&p, &opts).unwrap();
                assert_eq!(back.samples(), v.samples(), "{p:?}");
                assert_eq!(back.samples().is_mapped(), in_place(t, e, skip), "{p:?}");
                // Under the size files are mapped from (by default 64 MiB), read.
                let small = load_raw(&p, &spec).unwrap();
                assert!(!small.samples().is_mapped());
                assert_eq!(small.samples(), v.samples(), "{p:?}");
            }
            // Detached NRRD data, and attached: whatever the header's length, the same
            // samples, mapped or decoded.
            for (ext, compress) in [("nhdr", false), ("nrrd", false), ("nrrd", true)] {
                let p = dir.join(format!("v-{}-{e:?}-{compress}.{ext}", t.name()));
                save(
                    &v,
                    &p,
                    SaveOptions {
                        endian: e,
                        compress,
                    },
                )
                .unwrap();
                let back = load(&p, &mapped).unwrap();
                assert_eq!(back.samples(), v.samples(), "{p:?}");
                if compress {
                    assert!(!back.samples().is_mapped(), "{p:?}: decompressed");
                } else if ext == "nhdr" {
                    assert_eq!(back.samples().is_mapped(), in_place(t, e, 0), "{p:?}");
                } else {
                    let file = std::fs::read(&p).unwrap();
                    let start = file.windows(2).position(|w| w == b"\n\n").unwrap() + 2;
                    assert_eq!(back.samples().is_mapped(), in_place(t, e, start), "{p:?}");
                }
            }
        }
        // VTK appended raw data (little-endian, after an 8-byte size); zlib blocks decoded.
        for compress in [false, true] {
            let p = dir.join(format!("v-{}-{compress}.vti", t.name()));
            save(
                &v,
                &p,
                SaveOptions {
                    endian: Endian::Little,
                    compress,
                },
            )
            .unwrap();
            let back = load(&p, &mapped).unwrap();
            assert_eq!(back.samples(), v.samples(), "{p:?}");
            let file = std::fs::read(&p).unwrap();
            let start = file.windows(2).position(|w| w == b" _").unwrap() + 2 + 8;
            let mapped = !compress && in_place(t, Endian::Little, start);
            assert_eq!(back.samples().is_mapped(), mapped, "{p:?}");
        }
        // NIfTI, one file (little-endian, samples from byte 352) and a pair (from 0).
        let p = dir.join(format!("v-{}.nii", t.name()));
        save(&v, &p, SaveOptions::default()).unwrap();
        let back = load(&p, &mapped).unwrap();
        assert_eq!(back.samples(), v.samples());
        assert_eq!(back.samples().is_mapped(), in_place(t, Endian::Little, 352));
        let nii = std::fs::read(&p).unwrap();
        let (hdr, img) = (dir.join("pair.hdr"), dir.join("pair.img"));
        let mut head = nii[..348].to_vec();
        head[344..348].copy_from_slice(b"ni1\0");
        head[108..112].copy_from_slice(&0f32.to_le_bytes());
        std::fs::write(&hdr, &head).unwrap();
        std::fs::write(&img, &nii[352..]).unwrap();
        let back = load(&hdr, &mapped).unwrap();
        assert_eq!(back.samples(), v.samples());
        assert_eq!(back.samples().is_mapped(), in_place(t, Endian::Little, 0));
    }
}

#[test]
fn a_mapped_volume_classifies_and_renders_as_the_same_volume_in_memory() {
    use shearwarp::{Axis, ClassifyOptions, RenderSettings, Renderer, View};
    // The demo volume (128 x 128 x 84, over a million samples: the passes over it release
    // what they have read on the way) from a .den file, mapped, and from memory.
    let p = tmpdir("mapped-render").join("demo.den");
    std::fs::write(&p, shearwarp::DEMO_DEN).unwrap();
    let every = LoadOptions {
        map_from: Some(0),
        ..LoadOptions::default()
    };
    let mapped = load(&p, &every).unwrap();
    let owned = decode(shearwarp::DEMO_DEN, Format::Den, &p).unwrap();
    // By default a file this small is read.
    assert!(!load(&p, &LoadOptions::default())
        .unwrap()
        .samples()
        .is_mapped());
    assert!(mapped.samples().is_mapped() && !owned.samples().is_mapped());
    assert_eq!(mapped.stats(64), owned.stats(64));
    // After the passes released the pages, the samples read as before.
    assert_eq!(mapped.samples(), owned.samples());
    let view = View::builder()
        .size(96, 96)
        .rotate(Axis::Y, 30.0)
        .rotate(Axis::X, 20.0)
        .build()
        .unwrap();
    let settings = RenderSettings {
        lighting: Some(common::one_light()),
        ..RenderSettings::default()
    };
    let render = |v: &Volume| {
        let opts = ClassifyOptions {
            shading: true,
            ..ClassifyOptions::default()
        };
        let r = Renderer::new(v, &common::blue_gold(), opts).unwrap();
        r.render(&view, &settings).unwrap()
    };
    let (a, b) = (render(&mapped), render(&owned));
    assert_eq!(a.data, b.data);
    assert!(
        a.data.iter().any(|p| p[3] > 0.1),
        "the image shows something"
    );
}
