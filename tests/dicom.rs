//! DICOM series and multi-frame files, written by the tests with dicom-rs and read back:
//! order from the positions, spacing, rescale, transfer syntaxes, several series, and the
//! errors for gaps, duplicates and what this build does not decode.

use std::path::{Path, PathBuf};
use std::process::Command;

use dicom_core::value::{DataSetSequence, PixelFragmentSequence};
use dicom_core::{DataElement, Length, PrimitiveValue, VR};
use dicom_dictionary_std::{tags, uids};
use dicom_object::{FileMetaTableBuilder, InMemDicomObject, Tag};

use shearwarp::{load_files_with_info, load_with_info, Error, Format, LoadOptions, Samples};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("shearwarp-dicom-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ds(v: &[f64]) -> PrimitiveValue {
    PrimitiveValue::Strs(v.iter().map(|x| format!("{x}")).collect())
}

fn put(o: &mut InMemDicomObject, tag: Tag, vr: VR, v: PrimitiveValue) {
    o.put(DataElement::new(tag, vr, v));
}

fn seq(items: Vec<InMemDicomObject>) -> DataSetSequence<InMemDicomObject> {
    DataSetSequence::new(items, Length::UNDEFINED)
}

fn item(tag: Tag, vr: VR, v: PrimitiveValue) -> InMemDicomObject {
    InMemDicomObject::from_element_iter([DataElement::new(tag, vr, v)])
}

/// How a test slice or file is written.
#[derive(Clone)]
struct Spec {
    series: String,
    cols: u16,
    rows: u16,
    /// Row direction, then column direction (LPS).
    orientation: [f64; 6],
    /// Between rows, between columns.
    pixel_spacing: [f64; 2],
    slope: f64,
    intercept: f64,
    signed: bool,
    bits: u16,
    ts: &'static str,
}

impl Default for Spec {
    fn default() -> Self {
        Spec {
            series: "1.2.3.4.1".into(),
            cols: 6,
            rows: 4,
            orientation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            pixel_spacing: [0.6, 0.7],
            slope: 1.0,
            intercept: -1024.0,
            signed: false,
            bits: 16,
            ts: uids::EXPLICIT_VR_LITTLE_ENDIAN,
        }
    }
}

/// The image attributes every file carries.
fn image_object(s: &Spec, frames: usize) -> InMemDicomObject {
    let mut o = InMemDicomObject::new_empty();
    put(
        &mut o,
        tags::SOP_CLASS_UID,
        VR::UI,
        uids::CT_IMAGE_STORAGE.into(),
    );
    put(&mut o, tags::MODALITY, VR::CS, "CT".into());
    put(
        &mut o,
        tags::SERIES_INSTANCE_UID,
        VR::UI,
        s.series.as_str().into(),
    );
    put(&mut o, tags::SERIES_DESCRIPTION, VR::LO, "test head".into());
    put(
        &mut o,
        tags::SAMPLES_PER_PIXEL,
        VR::US,
        PrimitiveValue::from(1u16),
    );
    put(
        &mut o,
        tags::PHOTOMETRIC_INTERPRETATION,
        VR::CS,
        "MONOCHROME2".into(),
    );
    put(&mut o, tags::ROWS, VR::US, PrimitiveValue::from(s.rows));
    put(&mut o, tags::COLUMNS, VR::US, PrimitiveValue::from(s.cols));
    put(
        &mut o,
        tags::BITS_ALLOCATED,
        VR::US,
        PrimitiveValue::from(s.bits),
    );
    put(
        &mut o,
        tags::BITS_STORED,
        VR::US,
        PrimitiveValue::from(s.bits),
    );
    put(
        &mut o,
        tags::HIGH_BIT,
        VR::US,
        PrimitiveValue::from(s.bits - 1),
    );
    put(
        &mut o,
        tags::PIXEL_REPRESENTATION,
        VR::US,
        PrimitiveValue::from(s.signed as u16),
    );
    if frames > 1 {
        put(
            &mut o,
            tags::NUMBER_OF_FRAMES,
            VR::IS,
            format!("{frames}").into(),
        );
    }
    o
}

fn write(o: InMemDicomObject, s: &Spec, path: &Path, instance: &str) {
    let f = o
        .with_meta(
            FileMetaTableBuilder::new()
                .transfer_syntax(s.ts)
                .media_storage_sop_class_uid(uids::CT_IMAGE_STORAGE)
                .media_storage_sop_instance_uid(instance),
        )
        .unwrap();
    f.write_to_file(path).unwrap();
}

/// The stored pixel values of a slice: 16-bit words (or bytes) as written.
fn pixel_element(s: &Spec, stored: &[i32]) -> DataElement<InMemDicomObject> {
    if s.ts == uids::RLE_LOSSLESS {
        let bytes = rle_frames(s, stored);
        return DataElement::new(
            tags::PIXEL_DATA,
            VR::OB,
            PixelFragmentSequence::new(Vec::<u32>::new(), bytes),
        );
    }
    if s.bits == 8 {
        let v: Vec<u8> = stored.iter().map(|&x| x as u8).collect();
        DataElement::new(tags::PIXEL_DATA, VR::OB, PrimitiveValue::from(v))
    } else {
        let v: Vec<u16> = stored.iter().map(|&x| x as u16).collect();
        DataElement::new(tags::PIXEL_DATA, VR::OW, PrimitiveValue::U16(v.into()))
    }
}

/// RLE Lossless, one fragment a frame: a 64-byte header, then one PackBits segment per byte
/// plane, most significant first (literal runs only; a second route to the same samples).
fn rle_frames(s: &Spec, stored: &[i32]) -> Vec<Vec<u8>> {
    let plane = s.rows as usize * s.cols as usize;
    stored
        .chunks(plane)
        .map(|frame| {
            let planes: Vec<Vec<u8>> = if s.bits == 8 {
                vec![frame.iter().map(|&v| v as u8).collect()]
            } else {
                vec![
                    frame.iter().map(|&v| ((v as u16) >> 8) as u8).collect(),
                    frame.iter().map(|&v| v as u16 as u8).collect(),
                ]
            };
            let mut segments = Vec::new();
            for p in planes {
                let mut seg = Vec::new();
                for run in p.chunks(128) {
                    seg.push((run.len() - 1) as u8);
                    seg.extend_from_slice(run);
                }
                if seg.len() % 2 == 1 {
                    seg.push(0x80); // a no-op, to an even length
                }
                segments.push(seg);
            }
            let mut out = vec![0u8; 64];
            out[..4].copy_from_slice(&(segments.len() as u32).to_le_bytes());
            let mut offset = 64u32;
            for (k, seg) in segments.iter().enumerate() {
                out[4 + 4 * k..8 + 4 * k].copy_from_slice(&offset.to_le_bytes());
                offset += seg.len() as u32;
            }
            for seg in segments {
                out.extend(seg);
            }
            out
        })
        .collect()
}

/// One single-frame slice file at `position`, holding `stored` (its stored values).
fn slice_file(s: &Spec, path: &Path, position: [f64; 3], instance: usize, stored: &[i32]) {
    slice_file_with(s, path, position, instance, pixel_element(s, stored));
}

/// [`slice_file`] with its pixel data element given.
fn slice_file_with(
    s: &Spec,
    path: &Path,
    position: [f64; 3],
    instance: usize,
    pixels: DataElement<InMemDicomObject>,
) {
    let mut o = image_object(s, 1);
    put(
        &mut o,
        tags::INSTANCE_NUMBER,
        VR::IS,
        format!("{instance}").into(),
    );
    put(&mut o, tags::IMAGE_POSITION_PATIENT, VR::DS, ds(&position));
    put(
        &mut o,
        tags::IMAGE_ORIENTATION_PATIENT,
        VR::DS,
        ds(&s.orientation),
    );
    put(&mut o, tags::PIXEL_SPACING, VR::DS, ds(&s.pixel_spacing));
    put(&mut o, tags::SLICE_THICKNESS, VR::DS, ds(&[1.0]));
    put(&mut o, tags::RESCALE_SLOPE, VR::DS, ds(&[s.slope]));
    put(&mut o, tags::RESCALE_INTERCEPT, VR::DS, ds(&[s.intercept]));
    o.put(pixels);
    write(o, s, path, &format!("1.2.3.9.{instance}"));
}

/// The stored value of voxel (x, y, z): distinct everywhere, so any misordering shows.
fn stored_value(x: usize, y: usize, z: usize) -> i32 {
    (x + 10 * y + 100 * z) as i32
}

fn stored_slice(s: &Spec, z: usize) -> Vec<i32> {
    (0..s.rows as usize)
        .flat_map(|y| (0..s.cols as usize).map(move |x| stored_value(x, y, z)))
        .collect()
}

/// A series of `n` slices 1.5 mm apart along the normal, written in a shuffled order under
/// names and instance numbers that run against the positions.
fn series(dir: &Path, s: &Spec, n: usize) -> Vec<PathBuf> {
    series_of(dir, s, n, |k| stored_slice(s, k))
}

/// [`series`] with slice `k` holding `stored(k)`.
fn series_of(dir: &Path, s: &Spec, n: usize, stored: impl Fn(usize) -> Vec<i32>) -> Vec<PathBuf> {
    std::fs::create_dir_all(dir).unwrap();
    let o = s.orientation;
    let normal = [
        o[1] * o[5] - o[2] * o[4],
        o[2] * o[3] - o[0] * o[5],
        o[0] * o[4] - o[1] * o[3],
    ];
    let mut paths = Vec::new();
    for k in [3, 0, 4, 1, 2, 5, 6, 7].into_iter().filter(|&k| k < n) {
        let d = 10.0 + 1.5 * k as f64;
        let pos = [5.0 + d * normal[0], -3.0 + d * normal[1], d * normal[2]];
        // Names and instance numbers run backwards: only the positions tell the order.
        let p = dir.join(format!("IM{:04}", n - k));
        slice_file(s, &p, pos, n - k, &stored(k));
        paths.push(p);
    }
    paths
}

/// The volume's expected samples after the modality LUT.
fn expected(s: &Spec, n: usize) -> Vec<f64> {
    (0..n)
        .flat_map(|z| stored_slice(s, z))
        .map(|v| {
            let v = if s.signed && s.bits == 16 {
                v as u16 as i16 as f64
            } else {
                v as f64
            };
            v * s.slope + s.intercept
        })
        .collect()
}

fn as_f64(samples: &Samples) -> Vec<f64> {
    (0..samples.len()).map(|i| samples.get(i)).collect()
}

#[test]
fn a_ct_series_reads_in_the_order_of_its_positions() {
    let dir = tmpdir("ct");
    let s = Spec::default();
    series(&dir, &s, 5);
    std::fs::write(dir.join("README.txt"), "not DICOM").unwrap();
    let (v, info) = load_with_info(&dir, &LoadOptions::default()).unwrap();
    assert_eq!(info.format, Some(Format::Dicom));
    assert_eq!(v.dims(), [6, 4, 5]);
    let sp = v.spacing();
    assert!(
        (sp[0] - 0.7).abs() < 1e-9 && (sp[1] - 0.6).abs() < 1e-9,
        "{sp:?}"
    );
    assert!((sp[2] - 1.5).abs() < 1e-9, "{sp:?}");
    // HU: stored u16 plus the intercept -1024, so i16.
    assert!(
        matches!(v.samples(), Samples::I16(_)),
        "{:?}",
        v.sample_type()
    );
    assert_eq!(as_f64(v.samples()), expected(&s, 5));
    // DICOM's axial LPS layout, given in RAS.
    let d = v.direction().unwrap();
    assert_eq!(shearwarp::anatomical_letters(&d), "LPS");
    let notes = info.notes.join("\n");
    assert!(notes.contains("modality CT, 5 file(s)"), "{notes}");
    assert!(
        notes.contains("slope 1 and intercept -1024, as i16"),
        "{notes}"
    );
    assert!(notes.contains("skipped 1 file"), "{notes}");
    assert!(notes.contains("orientation LPS"), "{notes}");
    // The same files given one by one, in any order.
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().unwrap().to_str().unwrap().starts_with("IM"))
        .collect();
    files.sort();
    let (w, _) = load_files_with_info(&files, &LoadOptions::default()).unwrap();
    assert_eq!(w, v);
    // One file alone is one slice, its thickness the z spacing.
    let (one, _) = load_with_info(&files[0], &LoadOptions::default()).unwrap();
    assert_eq!(one.dims(), [6, 4, 1]);
    assert_eq!(one.spacing()[2], 1.0);
}

#[test]
fn an_oblique_sagittal_series_orders_along_its_normal() {
    // Rows along anterior-posterior, columns along superior-inferior, tilted: the normal
    // points mostly to the patient's left.
    let c = (10f64).to_radians().cos();
    let sn = (10f64).to_radians().sin();
    let s = Spec {
        orientation: [0.0, c, sn, 0.0, -sn, c],
        ..Spec::default()
    };
    let dir = tmpdir("sag");
    series(&dir, &s, 6);
    let (v, _) = load_with_info(&dir, &LoadOptions::default()).unwrap();
    assert_eq!(as_f64(v.samples()), expected(&s, 6));
    assert!((v.spacing()[2] - 1.5).abs() < 1e-6);
    let d = v.direction().unwrap();
    // The x axis runs along +y in LPS (posterior), i.e. -y in RAS.
    assert!(
        (d[0][1] + c).abs() < 1e-9 && (d[0][2] - sn).abs() < 1e-9,
        "{d:?}"
    );
}

#[test]
fn every_uncompressed_and_rle_transfer_syntax_reads_the_same_samples() {
    for (k, ts) in [
        uids::IMPLICIT_VR_LITTLE_ENDIAN,
        "1.2.840.10008.1.2.2", // explicit VR big endian (retired, still met)
        uids::DEFLATED_EXPLICIT_VR_LITTLE_ENDIAN,
        uids::RLE_LOSSLESS,
    ]
    .into_iter()
    .enumerate()
    {
        for (bits, signed, intercept) in [(16, true, 0.0), (8, false, 0.0)] {
            let s = Spec {
                ts,
                bits,
                signed,
                intercept,
                cols: 5,
                rows: 3,
                ..Spec::default()
            };
            let dir = tmpdir(&format!("ts{k}-{bits}"));
            series(&dir, &s, 3);
            let (v, info) = load_with_info(&dir, &LoadOptions::default())
                .unwrap_or_else(|e| panic!("{ts} {bits} bits: {e}"));
            let want: Vec<f64> = expected(&s, 3)
                .into_iter()
                .map(|x| {
                    if bits == 8 {
                        (x as i32 as u8) as f64
                    } else {
                        x
                    }
                })
                .collect();
            assert_eq!(as_f64(v.samples()), want, "{ts}, {bits} bits");
            let t = if bits == 8 { "as u8" } else { "as u16" };
            assert!(info.notes.join(" ").contains(t), "{ts}: {:?}", info.notes);
        }
    }
}

#[test]
fn a_jpeg_baseline_series_decodes_near_its_samples() {
    use dicom_pixeldata::Transcode;
    let dir = tmpdir("jpeg");
    let s = Spec {
        bits: 8,
        intercept: 0.0,
        cols: 16,
        rows: 16,
        ..Spec::default()
    };
    let native = tmpdir("jpeg-native");
    let files = series(&native, &s, 3);
    for f in &files {
        let mut obj = dicom_object::open_file(f).unwrap();
        obj.transcode(&dicom_transfer_syntax_registry::entries::JPEG_BASELINE.erased())
            .unwrap();
        obj.write_to_file(dir.join(f.file_name().unwrap())).unwrap();
    }
    let (a, _) = load_with_info(&native, &LoadOptions::default()).unwrap();
    let (b, info) = load_with_info(&dir, &LoadOptions::default()).unwrap();
    assert!(
        info.notes.join(" ").contains("JPEG Baseline"),
        "{:?}",
        info.notes
    );
    let (x, y) = (as_f64(a.samples()), as_f64(b.samples()));
    let rms = (x.iter().zip(&y).map(|(p, q)| (p - q).powi(2)).sum::<f64>() / x.len() as f64).sqrt();
    assert!(rms < 12.0, "JPEG RMS error {rms}");
    assert!(x != y || rms == 0.0);
}

/// JPEG 2000 (lossless) slices: three 6 x 4 codestreams in `tests/fixtures`, made with
/// OpenJPEG's `opj_compress -n 2` from 16-bit PGMs holding `stored_value` (see
/// `tests/fixtures/README.md`), decode to exactly those values.
#[test]
fn a_jpeg_2000_series_decodes_to_its_samples() {
    let s = Spec {
        ts: "1.2.840.10008.1.2.4.90",
        ..Spec::default()
    };
    let dir = tmpdir("j2k");
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    for k in [2usize, 0, 1] {
        let code = std::fs::read(fixtures.join(format!("slice{k}.j2k"))).unwrap();
        let px = DataElement::new(
            tags::PIXEL_DATA,
            VR::OB,
            PixelFragmentSequence::new(Vec::<u32>::new(), vec![code]),
        );
        slice_file_with(
            &s,
            &dir.join(format!("j{k}")),
            [0.0, 0.0, 1.5 * k as f64],
            k,
            px,
        );
    }
    let (v, info) = load_with_info(&dir, &LoadOptions::default()).unwrap();
    assert!(
        info.notes.join(" ").contains("JPEG 2000"),
        "{:?}",
        info.notes
    );
    assert_eq!(as_f64(v.samples()), expected(&s, 3));
}

/// JPEG-LS (lossless), with the dicom-jpegls feature: a series transcoded by CharLS decodes
/// to exactly its samples.
#[cfg(feature = "dicom-jpegls")]
#[test]
fn a_jpeg_ls_series_decodes_to_its_samples() {
    use dicom_pixeldata::Transcode;
    let s = Spec::default();
    let native = tmpdir("jls-native");
    let files = series(&native, &s, 3);
    let dir = tmpdir("jls");
    use dicom_transfer_syntax_registry::entries::JPEG_LS_LOSSLESS_IMAGE_COMPRESSION as JPEG_LS;
    for f in &files {
        let mut obj = dicom_object::open_file(f).unwrap();
        obj.transcode(&JPEG_LS.erased()).unwrap();
        obj.write_to_file(dir.join(f.file_name().unwrap())).unwrap();
    }
    let (v, info) = load_with_info(&dir, &LoadOptions::default()).unwrap();
    assert!(info.notes.join(" ").contains("JPEG-LS"), "{:?}", info.notes);
    assert_eq!(as_f64(v.samples()), expected(&s, 3));
}

#[test]
fn an_enhanced_multi_frame_file_orders_its_frames_by_position() {
    let s = Spec::default();
    let n = 4;
    let mut o = image_object(&s, n);
    let shared = InMemDicomObject::from_element_iter([
        DataElement::new(
            tags::PLANE_ORIENTATION_SEQUENCE,
            VR::SQ,
            seq(vec![item(
                tags::IMAGE_ORIENTATION_PATIENT,
                VR::DS,
                ds(&s.orientation),
            )]),
        ),
        DataElement::new(
            tags::PIXEL_MEASURES_SEQUENCE,
            VR::SQ,
            seq(vec![InMemDicomObject::from_element_iter([
                DataElement::new(tags::PIXEL_SPACING, VR::DS, ds(&s.pixel_spacing)),
                DataElement::new(tags::SLICE_THICKNESS, VR::DS, ds(&[2.0])),
            ])]),
        ),
        DataElement::new(
            tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE,
            VR::SQ,
            seq(vec![InMemDicomObject::from_element_iter([
                DataElement::new(tags::RESCALE_SLOPE, VR::DS, ds(&[1.0])),
                DataElement::new(tags::RESCALE_INTERCEPT, VR::DS, ds(&[-1024.0])),
            ])]),
        ),
    ]);
    o.put(DataElement::new(
        tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE,
        VR::SQ,
        seq(vec![shared]),
    ));
    // Frames stored from the top down: frame f lies at slice n - 1 - f.
    let order: Vec<usize> = (0..n).rev().collect();
    let per_frame = order
        .iter()
        .map(|&k| {
            InMemDicomObject::from_element_iter([DataElement::new(
                tags::PLANE_POSITION_SEQUENCE,
                VR::SQ,
                seq(vec![item(
                    tags::IMAGE_POSITION_PATIENT,
                    VR::DS,
                    ds(&[0.0, 0.0, 2.0 * k as f64]),
                )]),
            )])
        })
        .collect();
    o.put(DataElement::new(
        tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE,
        VR::SQ,
        seq(per_frame),
    ));
    let stored: Vec<i32> = order.iter().flat_map(|&k| stored_slice(&s, k)).collect();
    o.put(pixel_element(&s, &stored));
    let dir = tmpdir("enhanced");
    let p = dir.join("enhanced.dcm");
    write(o, &s, &p, "1.2.3.9.77");
    let (v, info) = load_with_info(&p, &LoadOptions::default()).unwrap();
    assert_eq!(v.dims(), [6, 4, 4]);
    assert_eq!(as_f64(v.samples()), expected(&s, 4));
    assert!((v.spacing()[2] - 2.0).abs() < 1e-9);
    assert!(
        info.notes.join(" ").contains("multi-frame: 4 frames"),
        "{:?}",
        info.notes
    );
    // Recognised by content under any name.
    let q = dir.join("enhanced.bin.data");
    std::fs::copy(&p, &q).unwrap();
    assert_eq!(load_with_info(&q, &LoadOptions::default()).unwrap().0, v);
}

#[test]
fn gaps_and_duplicates_are_named() {
    let s = Spec::default();
    // A missing slice: 0, 1.5, 4.5, 6.0 ...
    let dir = tmpdir("gap");
    let files = series(&dir, &s, 6);
    let missing = files.iter().find(|p| p.ends_with("IM0004")).unwrap(); // k = 2
    std::fs::remove_file(missing).unwrap();
    let e = load_with_info(&dir, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("uneven slice gaps") && e.contains("missing slice"),
        "{e}"
    );
    assert!(e.contains("IM0005") && e.contains("IM0003"), "{e}");
    // Small jitter (0.4% of the gap) is a warning.
    let dir = tmpdir("jitter");
    for k in 0..4 {
        let z = 1.5 * k as f64 + if k == 2 { 0.006 } else { 0.0 };
        slice_file(
            &s,
            &dir.join(format!("s{k}")),
            [0.0, 0.0, z],
            k,
            &stored_slice(&s, k),
        );
    }
    let (v, info) = load_with_info(&dir, &LoadOptions::default()).unwrap();
    assert_eq!(as_f64(v.samples()), expected(&s, 4));
    assert!(
        info.notes
            .iter()
            .any(|n| n.starts_with("warning: slice gaps vary")),
        "{:?}",
        info.notes
    );
    // Two slices at one position.
    slice_file(
        &s,
        &dir.join("dup"),
        [0.0, 0.0, 1.5],
        9,
        &stored_slice(&s, 0),
    );
    let e = load_with_info(&dir, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("two slices at the same position"), "{e}");
}

#[test]
fn several_series_are_listed_and_one_is_picked_by_uid() {
    let dir = tmpdir("two");
    let a = Spec::default();
    let b = Spec {
        series: "1.2.3.4.2".into(),
        intercept: 0.0,
        ..Spec::default()
    };
    series(&dir.join("a"), &a, 3);
    series(&dir.join("b"), &b, 4);
    let e = load_with_info(&dir, &LoadOptions::default()).unwrap_err();
    assert!(matches!(e, Error::SeveralSeries { .. }), "{e}");
    let m = e.to_string();
    assert!(
        m.contains("1.2.3.4.1") && m.contains("1.2.3.4.2") && m.contains("4 file(s)"),
        "{m}"
    );
    let pick = |uid: &str| LoadOptions {
        series: Some(uid.into()),
        ..LoadOptions::default()
    };
    let (v, _) = load_with_info(&dir, &pick("1.2.3.4.2")).unwrap();
    assert_eq!(v.dims()[2], 4);
    assert_eq!(as_f64(v.samples()), expected(&b, 4));
    let e = load_with_info(&dir, &pick("9.9")).unwrap_err().to_string();
    assert!(e.contains("no series 9.9"), "{e}");
}

#[test]
fn what_is_not_decoded_is_named() {
    let dir = tmpdir("unsupported");
    // JPEG XL pixel data (never decoded here), and JPEG-LS (decoded only with the
    // dicom-jpegls feature).
    let mut syntaxes = vec![("1.2.840.10008.1.2.4.110", "JPEG XL")];
    if cfg!(not(feature = "dicom-jpegls")) {
        syntaxes.push(("1.2.840.10008.1.2.4.80", "JPEG-LS"));
    }
    for (ts, name) in syntaxes {
        let s = Spec {
            ts,
            ..Spec::default()
        };
        let mut o = image_object(&s, 1);
        o.put(DataElement::new(
            tags::PIXEL_DATA,
            VR::OB,
            PixelFragmentSequence::new(Vec::<u32>::new(), vec![vec![0xFFu8, 0xD8, 0xFF, 0xD9]]),
        ));
        let p = dir.join("compressed.dcm");
        write(o, &s, &p, "1.2.3.9.5");
        let e = load_with_info(&p, &LoadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(name) && e.contains("not decoded by this build"),
            "{e}"
        );
    }
    // Colour.
    let s = Spec {
        bits: 8,
        ..Spec::default()
    };
    let mut o = image_object(&s, 1);
    put(
        &mut o,
        tags::SAMPLES_PER_PIXEL,
        VR::US,
        PrimitiveValue::from(3u16),
    );
    put(
        &mut o,
        tags::PHOTOMETRIC_INTERPRETATION,
        VR::CS,
        "RGB".into(),
    );
    put(
        &mut o,
        tags::PLANAR_CONFIGURATION,
        VR::US,
        PrimitiveValue::from(0u16),
    );
    o.put(DataElement::new(
        tags::PIXEL_DATA,
        VR::OB,
        PrimitiveValue::from(vec![7u8; 72]),
    ));
    let p = dir.join("rgb.dcm");
    write(o, &s, &p, "1.2.3.9.6");
    let e = load_with_info(&p, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("3 samples per pixel (RGB)"), "{e}");
    // No positions in a series of two: the order is unknown.
    let mut o = image_object(&Spec::default(), 1);
    o.put(pixel_element(
        &Spec::default(),
        &stored_slice(&Spec::default(), 0),
    ));
    write(
        o.clone(),
        &Spec::default(),
        &dir.join("np1.dcm"),
        "1.2.3.9.7",
    );
    write(o, &Spec::default(), &dir.join("np2.dcm"), "1.2.3.9.8");
    let files = [dir.join("np1.dcm"), dir.join("np2.dcm")];
    let e = load_files_with_info(&files, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no ImagePositionPatient"), "{e}");
    // A file that is not DICOM among files given one by one.
    std::fs::write(dir.join("x.txt"), "hello").unwrap();
    let files = [dir.join("np1.dcm"), dir.join("x.txt")];
    let e = load_files_with_info(&files, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("x.txt") && e.contains("not a DICOM file"), "{e}");
}

fn run(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_shearwarp"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

/// The CLI: a folder, the files one by one and the raw samples render the same image;
/// `info` says what it read; several series name `--series`.
#[test]
fn a_dicom_series_renders_as_its_samples_given_raw() {
    let d = tmpdir("cli");
    let s = Spec {
        cols: 20,
        rows: 16,
        pixel_spacing: [1.0, 1.0],
        ..Spec::default()
    };
    // A ball of bone (stored 2000, 976 HU) in soft tissue (stored 1000, -24 HU).
    let ball = |k: usize| -> Vec<i32> {
        (0..16)
            .flat_map(|y| {
                (0..20).map(move |x| {
                    let (dx, dy, dz) = (x as f64 - 10.0, y as f64 - 8.0, (k as f64 - 4.0) * 1.5);
                    if dx * dx + dy * dy + dz * dz < 30.0 {
                        2000
                    } else {
                        1000
                    }
                })
            })
            .collect()
    };
    let files = series_of(&d.join("ct"), &s, 8, ball);
    let hu: Vec<f64> = (0..8).flat_map(ball).map(|v| v as f64 - 1024.0).collect();
    let raw: Vec<u8> = hu.iter().flat_map(|&v| (v as i16).to_le_bytes()).collect();
    std::fs::write(d.join("ct.raw"), raw).unwrap();
    // (One preset for both: the DICOM files say CT, the raw file says nothing.)
    let common = [
        "--rotate", "y:35", "--rotate", "x:-20", "--size", "48", "--preset", "ct-bone",
    ];
    let render = |args: &[&str]| -> Vec<u8> {
        let o = run(
            &d,
            &[&["render"][..], args, &common, &["-o", "out.png"]].concat(),
        );
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        std::fs::read(d.join("out.png")).unwrap()
    };
    let reference = render(&[
        "ct.raw",
        "--dims",
        "20,16,8",
        "--type",
        "i16",
        "--spacing",
        "1,1,1.5",
    ]);
    assert!(
        render(&["ct"]) == reference,
        "the folder's render differs from the raw one"
    );
    let names: Vec<String> = files
        .iter()
        .map(|p| format!("ct/{}", p.file_name().unwrap().to_str().unwrap()))
        .collect();
    let mut args: Vec<&str> = names.iter().map(String::as_str).collect();
    assert!(
        render(&args) == reference,
        "the files' render differs from the raw one"
    );
    args.insert(0, "info");
    let o = run(&d, &args);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && out.contains("format    Dicom"),
        "{out}"
    );
    assert!(
        out.contains("dims      20 x 16 x 8") && out.contains("type      i16"),
        "{out}"
    );
    assert!(
        out.contains("default   ct-bone over") && out.contains("the file says CT"),
        "{out}"
    );
    let img = image::load_from_memory(&reference).unwrap().to_luma8();
    assert!(img.pixels().any(|p| p[0] > 30), "an empty picture");
    // Two series: the error lists them and names the flag; --series picks one.
    series(
        &d.join("ct/other"),
        &Spec {
            series: "1.2.3.4.99".into(),
            ..s.clone()
        },
        3,
    );
    let o = run(&d, &["info", "ct"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("1.2.3.4.99") && err.contains("--series UID"),
        "{err}"
    );
    assert!(render(&["ct", "--series", "1.2.3.4.1"]) == reference);
}
