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
        for ext in ["nrrd", "nhdr", "mhd", "mha"] {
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
    let v = load(
        &p,
        &LoadOptions {
            raw: None,
            spacing: Some([1.0, 2.0, 3.0]),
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
        ("nrrd-not-diagonal", Format::Nrrd, nrrd("type: uchar\ndimension: 3\nsizes: 2 2 2\nspace directions: (1,1,0) (0,1,0) (0,0,1)\nencoding: raw\n", &[0; 8]), "diagonal"),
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
        out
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
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400), f in 0usize..3) {
            let format = [Format::Nrrd, Format::Mha, Format::Den][f];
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
        fn mutated_valid_files_never_panic(which in 0usize..5, cut in 0usize..400, flips in proptest::collection::vec((0usize..400, 0u8..8), 0..6)) {
            let (format, mut bytes) = valid_headers().swap_remove(which);
            for (pos, bit) in flips {
                let i = pos % bytes.len();
                bytes[i] ^= 1 << bit;
            }
            bytes.truncate(cut.min(bytes.len()));
            let _ = decode(&bytes, format, Path::new("fuzz"));
        }
    }
}
