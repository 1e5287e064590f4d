//! DICOM, read with dicom-rs (`dicom-object` for the data set, `dicom-pixeldata` for the
//! pixel data in every transfer syntax it decodes): a series of single-frame slices (a
//! folder, or a list of files) or one multi-frame (enhanced) file.
//!
//! The slices are ordered by their position along the slice normal (ImagePositionPatient
//! projected on the cross product of ImageOrientationPatient's row and column directions),
//! never by file name or instance number; the z spacing is the distance between those
//! positions (SliceThickness only when there is one slice, or a multi-frame file without
//! positions). Gaps that differ by more than 1% are an error naming the two slices (a
//! missing slice, usually); smaller differences are a warning in the notes. The modality LUT
//! (RescaleSlope, RescaleIntercept) is applied; the result is stored as i16 where every value
//! is an integer that fits (CT in Hounsfield units), else u16 or u8 where those fit, else
//! f32. DICOM's patient space is LPS; the volume's direction is given in RAS, as every
//! loader's.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use dicom_dictionary_std::tags;
use dicom_object::mem::InMemElement;
use dicom_object::{DefaultDicomObject, InMemDicomObject, OpenFileOptions, Tag};
use dicom_pixeldata::PixelDecoder;
use dicom_transfer_syntax_registry::{TransferSyntaxIndex, TransferSyntaxRegistry};

use super::{check_dims, sample_bytes};
use crate::error::{Error, Result};
use crate::volume::{Direction, SampleType, Samples, Volume};

/// Gaps between slices may differ by this fraction of their mean before it is an error.
const GAP_TOLERANCE: f64 = 0.01;

/// Whether `bytes` start a DICOM Part 10 file (the `DICM` magic after the preamble).
pub(super) fn looks_like(bytes: &[u8]) -> bool {
    bytes.get(128..132) == Some(b"DICM")
}

/// Whether the file at `path` is a DICOM Part 10 file, from its first 132 bytes.
fn is_dicom_file(path: &Path) -> bool {
    let mut head = [0u8; 132];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok()
        && looks_like(&head)
}

/// Whether a folder holds DICOM files (at any depth), so that it reads as a series and not
/// as a stack of TIFF or PNG slices.
pub(super) fn folder_has_dicom(dir: &Path) -> bool {
    let mut files = Vec::new();
    walk(dir, 0, &mut files);
    files.iter().any(|f| is_dicom_file(f))
}

/// The regular files under `dir`, to a small depth (series often sit one or two folders
/// down), in no particular order: the order is taken from the slices' positions.
fn walk(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        match e.file_type() {
            Ok(t) if t.is_dir() && depth < 4 => walk(&p, depth + 1, out),
            Ok(t) if t.is_file() => out.push(p),
            _ => {}
        }
    }
}

/// What one file says about itself and its place in a series (read up to the pixel data).
struct Header {
    path: PathBuf,
    series: String,
    description: String,
    modality: String,
    rows: u32,
    cols: u32,
    frames: u32,
    /// Row direction (along x), then column direction (along y), in LPS.
    orientation: Option<[f64; 6]>,
    /// One per frame.
    positions: Vec<Option<[f64; 3]>>,
    /// Between rows (y), then between columns (x), in mm.
    pixel_spacing: Option<[f64; 2]>,
    thickness: Option<f64>,
    between: Option<f64>,
}

/// Reads a DICOM file held in memory: a multi-frame file gives its frames as the slices, a
/// single-frame file one slice. How it was read goes to `notes`.
pub(super) fn parse_dicom(
    bytes: &[u8],
    path: &Path,
    limit: Option<u64>,
    notes: &mut Vec<String>,
) -> Result<Volume> {
    let obj = object_from_bytes(bytes, path, None)?;
    let h = header(&obj, path)?;
    let mut notes_out = series_notes(&h, 1);
    let vol = assemble(vec![(h, Some(obj))], path, limit, &mut notes_out)?;
    notes.extend(notes_out);
    Ok(vol)
}

/// Reads one series from a folder (at any depth) or from the files given. With several
/// series present, `series` (a SeriesInstanceUID) picks one; without it that is an error
/// listing them. How it was read goes to `notes`.
pub(super) fn parse_series(
    paths: &[PathBuf],
    origin: &Path,
    opts: &super::LoadOptions,
    notes: &mut Vec<String>,
) -> Result<Volume> {
    let series = opts.series.as_deref();
    let mut files = Vec::new();
    for p in paths {
        if p.is_dir() {
            walk(p, 0, &mut files);
        } else {
            files.push(p.clone());
        }
    }
    let given_one_by_one = paths.iter().all(|p| !p.is_dir());
    let mut skipped = 0usize;
    let mut headers = Vec::new();
    for f in &files {
        if !is_dicom_file(f) {
            if given_one_by_one {
                return Err(Error::format(
                    f,
                    "not a DICOM file (no DICM magic at byte 128)",
                ));
            }
            skipped += 1;
            continue;
        }
        // Read whole (the length check needs the file's end) but parsed only up to the pixel
        // data; the bytes are dropped, and read again (from the page cache) for the series
        // picked, so that a folder of several series never holds them all at once.
        let bytes = std::fs::read(f).map_err(|e| Error::io(f, e))?;
        let obj = object_from_bytes(&bytes, f, Some(tags::PIXEL_DATA))?;
        // A DICOMDIR, a structured report or a presentation state: no image to stack.
        if obj.get(tags::ROWS).is_none() {
            skipped += 1;
            continue;
        }
        headers.push(header(&obj, f)?);
    }
    if headers.is_empty() {
        return Err(Error::format(origin, "holds no DICOM image files"));
    }
    let mut by_series: BTreeMap<String, Vec<Header>> = BTreeMap::new();
    for h in headers {
        by_series.entry(h.series.clone()).or_default().push(h);
    }
    let chosen = match series {
        Some(uid) => by_series
            .remove(uid.trim())
            .ok_or_else(|| Error::SeveralSeries {
                path: origin.into(),
                msg: format!("no series {uid} here; it holds {}", list(&by_series)),
            })?,
        None if by_series.len() > 1 => {
            return Err(Error::SeveralSeries {
                path: origin.into(),
                msg: format!(
                    "holds {} series, pick one by its SeriesInstanceUID: {}",
                    by_series.len(),
                    list(&by_series)
                ),
            })
        }
        None => by_series.into_values().next().expect("one series"),
    };
    let mut notes_out = series_notes(&chosen[0], chosen.len());
    if skipped > 0 {
        notes_out.push(format!(
            "skipped {skipped} file(s) that hold no DICOM image"
        ));
    }
    let vol = assemble(
        chosen.into_iter().map(|h| (h, None)).collect(),
        origin,
        opts.max_memory,
        &mut notes_out,
    )?;
    notes.extend(notes_out);
    Ok(vol)
}

/// The series found, one a line: UID, modality, description, files, size.
fn list(by_series: &BTreeMap<String, Vec<Header>>) -> String {
    let mut s = String::new();
    for (uid, hs) in by_series {
        let h = &hs[0];
        s.push_str(&format!(
            "\n  {} {} '{}' {} file(s), {}x{}",
            if uid.is_empty() { "(no UID)" } else { uid },
            if h.modality.is_empty() {
                "?"
            } else {
                &h.modality
            },
            h.description,
            hs.len(),
            h.cols,
            h.rows
        ));
    }
    s
}

fn series_notes(h: &Header, files: usize) -> Vec<String> {
    let mut v = vec![format!(
        "DICOM, modality {}, {} file(s), series {}{}",
        if h.modality.is_empty() {
            "?"
        } else {
            &h.modality
        },
        files,
        if h.series.is_empty() {
            "(no UID)"
        } else {
            &h.series
        },
        if h.description.is_empty() {
            String::new()
        } else {
            format!(" '{}'", h.description)
        }
    )];
    if h.frames > 1 {
        v.push(format!("multi-frame: {} frames, one a slice", h.frames));
    }
    v
}

/// The data set of a file's bytes (with or without the preamble), up to `until` or whole.
fn object_from_bytes(bytes: &[u8], path: &Path, until: Option<Tag>) -> Result<DefaultDicomObject> {
    let body = if looks_like(bytes) {
        &bytes[128..]
    } else {
        bytes
    };
    check_lengths(body).map_err(|m| Error::format(path, m))?;
    let opts = match until {
        Some(t) => OpenFileOptions::new().read_until(t),
        None => OpenFileOptions::new(),
    };
    opts.read_preamble(dicom_object::file::ReadPreamble::Never)
        .from_reader(body)
        .map_err(|e| Error::format(path, format!("not readable as DICOM: {e}")))
}

/// Refuses an element whose length claims more bytes than the file holds, before dicom-rs
/// reserves that length (it would, up to 4 GiB an element). Walks the element headers only:
/// the file meta group (explicit VR little endian, always), then the data set in the
/// transfer syntax the meta group names, unless it is deflated (left to the decoder).
/// Sequences and items are stepped into; encapsulated pixel data's fragments are checked one
/// by one.
fn check_lengths(body: &[u8]) -> std::result::Result<(), String> {
    let Some(rest) = body.strip_prefix(b"DICM") else {
        return Ok(()); // not Part 10: dicom-rs says what it is not
    };
    let mut pos = 0usize;
    let mut syntax = String::new();
    // The meta group.
    while rest.len() >= pos + 8 && rest[pos..pos + 2] == [2, 0] {
        let (tag, len, at) = element(rest, pos, true, false)?;
        if len == u32::MAX {
            return Err("a file meta element of undefined length".into());
        }
        if tag == (0x0002, 0x0010) {
            syntax = String::from_utf8_lossy(&rest[at..at + len as usize])
                .trim_end_matches(['\0', ' '])
                .to_string();
        }
        pos = at + len as usize;
    }
    let (explicit, big) = match syntax.as_str() {
        "1.2.840.10008.1.2" => (false, false),
        "1.2.840.10008.1.2.2" => (true, true),
        "1.2.840.10008.1.2.1.99" => return Ok(()),
        _ => (true, false),
    };
    let mut fragments = false;
    while rest.len() >= pos + 8 {
        let (tag, len, at) = element(rest, pos, explicit, big)?;
        pos = at;
        match (tag, len) {
            // Items of a sequence and their delimiters: step in.
            ((0xFFFE, 0xE000), n) if fragments => pos += n as usize,
            ((0xFFFE, 0xE0DD), _) => fragments = false,
            ((0xFFFE, _), _) => {}
            // Encapsulated pixel data: fragments follow.
            ((0x7FE0, 0x0010), u32::MAX) => fragments = true,
            // A sequence (or an element of undefined length): step in.
            (_, u32::MAX) => {}
            _ if is_sequence(rest, at, explicit) => {}
            (_, n) => pos += n as usize,
        }
    }
    Ok(())
}

/// Whether the element whose value starts at `at` is an explicit-VR sequence (its VR sits
/// eight bytes before the value, ahead of two reserved bytes and a 4-byte length).
fn is_sequence(b: &[u8], at: usize, explicit: bool) -> bool {
    explicit && at >= 8 && &b[at - 8..at - 6] == b"SQ"
}

/// The tag, the value length and where the value starts, of the element header at `pos`
/// (at least 8 bytes before the end); an error when a defined length runs past the end.
fn element(
    b: &[u8],
    pos: usize,
    explicit: bool,
    big: bool,
) -> std::result::Result<((u16, u16), u32, usize), String> {
    let u16_at = |o: usize| {
        let v = [b[o], b[o + 1]];
        if big {
            u16::from_be_bytes(v)
        } else {
            u16::from_le_bytes(v)
        }
    };
    let u32_at = |o: usize| {
        let v = [b[o], b[o + 1], b[o + 2], b[o + 3]];
        if big {
            u32::from_be_bytes(v)
        } else {
            u32::from_le_bytes(v)
        }
    };
    let tag = (u16_at(pos), u16_at(pos + 2));
    let name = format!("element ({:04X},{:04X})", tag.0, tag.1);
    // A VR that is not one of the short ones reads with a 4-byte length (as dicom-rs
    // reads an unknown VR: as UN).
    let long_vr = !matches!(
        &b[pos + 4..pos + 6],
        b"AE"
            | b"AS"
            | b"AT"
            | b"CS"
            | b"DA"
            | b"DS"
            | b"DT"
            | b"FL"
            | b"FD"
            | b"IS"
            | b"LO"
            | b"LT"
            | b"PN"
            | b"SH"
            | b"SL"
            | b"SS"
            | b"ST"
            | b"TM"
            | b"UI"
            | b"UL"
            | b"US"
    );
    let (len, at) = if tag.0 == 0xFFFE || !explicit {
        (u32_at(pos + 4), pos + 8)
    } else if long_vr {
        if b.len() < pos + 12 {
            return Err(format!("{name} is cut off"));
        }
        (u32_at(pos + 8), pos + 12)
    } else {
        (u16_at(pos + 6) as u32, pos + 8)
    };
    let left = b.len() - at;
    if len != u32::MAX && len as usize > left {
        return Err(format!(
            "{name} claims {len} bytes, the file has {left} left"
        ));
    }
    Ok((tag, len, at))
}

fn open(path: &Path) -> Result<DefaultDicomObject> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    object_from_bytes(&bytes, path, None)
}

fn text(obj: &InMemDicomObject, tag: Tag) -> String {
    obj.get(tag)
        .and_then(|e| e.to_str().ok())
        .map(|s| s.trim().trim_end_matches('\0').trim().to_string())
        .unwrap_or_default()
}

fn floats(e: Option<&InMemElement>) -> Option<Vec<f64>> {
    let v = e?.to_multi_float64().ok()?;
    v.iter().all(|x| x.is_finite()).then_some(v)
}

fn float(e: Option<&InMemElement>) -> Option<f64> {
    floats(e)?.first().copied()
}

fn fixed<const N: usize>(v: Option<Vec<f64>>) -> Option<[f64; N]> {
    v.and_then(|v| <[f64; N]>::try_from(v.get(..N)?).ok())
}

/// `tag` inside the first item of the functional group `group` of `item` (a per-frame or
/// the shared functional groups item).
fn in_group(item: Option<&InMemDicomObject>, group: Tag, tag: Tag) -> Option<&InMemElement> {
    item?.get(group)?.items()?.first()?.get(tag)
}

fn header(obj: &DefaultDicomObject, path: &Path) -> Result<Header> {
    let err = |m: String| Error::format(path, m);
    let int = |tag: Tag, name: &str| -> Result<u32> {
        let e = obj
            .get(tag)
            .ok_or_else(|| err(format!("no {name} element: not an image")))?;
        e.to_int::<u32>()
            .map_err(|_| err(format!("{name} is not a number")))
    };
    let rows = int(tags::ROWS, "Rows")?;
    let cols = int(tags::COLUMNS, "Columns")?;
    let frames = match obj.get(tags::NUMBER_OF_FRAMES) {
        Some(e) => e
            .to_int::<u32>()
            .map_err(|_| err("NumberOfFrames is not a number".into()))?,
        None => 1,
    };
    check_dims([cols as usize, rows as usize, frames as usize], path)?;
    let shared = obj
        .get(tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE)
        .and_then(|e| e.items())
        .and_then(|i| i.first());
    let per_frame = obj
        .get(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE)
        .and_then(|e| e.items());
    let frame_item = |k: usize| per_frame.and_then(|p| p.get(k));
    // Enhanced files keep the geometry in functional groups (per frame, else shared),
    // classic files at the top level.
    let grouped = |k: usize, group: Tag, tag: Tag| {
        in_group(frame_item(k), group, tag)
            .or_else(|| in_group(shared, group, tag))
            .or_else(|| obj.get(tag))
    };
    let orientation = fixed::<6>(floats(grouped(
        0,
        tags::PLANE_ORIENTATION_SEQUENCE,
        tags::IMAGE_ORIENTATION_PATIENT,
    )));
    let positions = (0..frames as usize)
        .map(|k| {
            let e = in_group(
                frame_item(k),
                tags::PLANE_POSITION_SEQUENCE,
                tags::IMAGE_POSITION_PATIENT,
            )
            .or_else(|| {
                (frames == 1)
                    .then(|| obj.get(tags::IMAGE_POSITION_PATIENT))
                    .flatten()
            });
            fixed::<3>(floats(e))
        })
        .collect();
    let pixel_spacing = fixed::<2>(floats(grouped(
        0,
        tags::PIXEL_MEASURES_SEQUENCE,
        tags::PIXEL_SPACING,
    )))
    .filter(|s| s[0] > 0.0 && s[1] > 0.0);
    let thickness = float(grouped(
        0,
        tags::PIXEL_MEASURES_SEQUENCE,
        tags::SLICE_THICKNESS,
    ))
    .filter(|t| *t > 0.0);
    let between = float(grouped(
        0,
        tags::PIXEL_MEASURES_SEQUENCE,
        tags::SPACING_BETWEEN_SLICES,
    ))
    .filter(|t| *t > 0.0);
    Ok(Header {
        path: path.to_path_buf(),
        series: text(obj, tags::SERIES_INSTANCE_UID),
        description: text(obj, tags::SERIES_DESCRIPTION),
        modality: text(obj, tags::MODALITY),
        rows,
        cols,
        frames,
        orientation,
        positions,
        pixel_spacing,
        thickness,
        between,
    })
}

/// One slice of the volume: which file, which frame, where.
struct Slice {
    file: usize,
    frame: u32,
    position: Option<[f64; 3]>,
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn unit(a: [f64; 3]) -> Option<[f64; 3]> {
    let n = dot(a, a).sqrt();
    (n > 1e-6).then(|| [a[0] / n, a[1] / n, a[2] / n])
}

/// The slices in order along the normal, the spacing and the direction (RAS).
fn geometry(
    files: &[Header],
    origin: &Path,
    notes: &mut Vec<String>,
) -> Result<(Vec<Slice>, [f64; 3], Option<Direction>)> {
    let first = &files[0];
    let err = |p: &Path, m: String| Error::format(p, m);
    for h in files {
        if (h.rows, h.cols) != (first.rows, first.cols) {
            return Err(err(
                &h.path,
                format!(
                    "{}x{} pixels, the series' first slice ({}) has {}x{}",
                    h.cols,
                    h.rows,
                    first.path.display(),
                    first.cols,
                    first.rows
                ),
            ));
        }
        let differs = match (h.orientation, first.orientation) {
            (Some(a), Some(b)) => a.iter().zip(b).any(|(x, y)| (x - y).abs() > 1e-4),
            (a, b) => a.is_some() != b.is_some(),
        };
        if differs {
            return Err(err(
                &h.path,
                format!(
                    "its ImageOrientationPatient differs from the series' first slice's ({}): not one stack",
                    first.path.display()
                ),
            ));
        }
    }
    let mut slices: Vec<Slice> = files
        .iter()
        .enumerate()
        .flat_map(|(i, h)| {
            (0..h.frames).map(move |k| Slice {
                file: i,
                frame: k,
                position: h.positions[k as usize],
            })
        })
        .collect();
    let (xs, ys) = match first.pixel_spacing {
        Some([row, col]) => (col, row),
        None => {
            notes.push("PixelSpacing not given: x and y spacing 1".into());
            (1.0, 1.0)
        }
    };
    let fallback_z = || first.between.or(first.thickness);
    let axes = first.orientation.and_then(|o| {
        let r = unit([o[0], o[1], o[2]])?;
        let c = unit([o[3], o[4], o[5]])?;
        let n = unit(cross(r, c))?;
        (dot(r, c).abs() < 1e-3).then_some((r, c, n))
    });
    if first.orientation.is_some() && axes.is_none() {
        return Err(err(
            &first.path,
            "ImageOrientationPatient does not hold two perpendicular unit directions".into(),
        ));
    }
    let describe = |s: &Slice| {
        let p = &files[s.file].path;
        if files[s.file].frames > 1 {
            format!("frame {} of {}", s.frame, p.display())
        } else {
            p.display().to_string()
        }
    };
    let z = if slices.len() == 1 {
        fallback_z().unwrap_or(1.0)
    } else if let (Some((_, _, n)), true) = (axes, slices.iter().all(|s| s.position.is_some())) {
        let d = |s: &Slice| dot(s.position.expect("checked"), n);
        slices.sort_by(|a, b| d(a).total_cmp(&d(b)));
        let along: Vec<f64> = slices.iter().map(d).collect();
        let mean = (along[along.len() - 1] - along[0]) / (along.len() - 1) as f64;
        for (k, w) in along.windows(2).enumerate() {
            if w[1] - w[0] < 1e-4 * mean.max(1e-3) {
                return Err(err(
                    origin,
                    format!(
                        "two slices at the same position ({:.3} mm along the normal): {} and {}",
                        w[0],
                        describe(&slices[k]),
                        describe(&slices[k + 1])
                    ),
                ));
            }
        }
        let mut worst = (0.0f64, 0usize);
        for (k, w) in along.windows(2).enumerate() {
            let dev = ((w[1] - w[0]) - mean).abs() / mean;
            if dev > worst.0 {
                worst = (dev, k);
            }
        }
        if worst.0 > GAP_TOLERANCE {
            let k = worst.1;
            let gap = along[k + 1] - along[k];
            let typical = median_gap(&along);
            return Err(err(
                origin,
                format!(
                    "uneven slice gaps: {} and {} are {gap:.3} mm apart where the others are {typical:.3} mm{}",
                    describe(&slices[k]),
                    describe(&slices[k + 1]),
                    if gap > 1.5 * typical { " (a missing slice?)" } else { "" }
                ),
            ));
        }
        if worst.0 > 1e-4 {
            notes.push(format!(
                "warning: slice gaps vary by up to {:.2}% of their mean {mean:.4} mm (within the {:.0}% allowed)",
                100.0 * worst.0,
                100.0 * GAP_TOLERANCE
            ));
        }
        notes.push(format!(
            "slices ordered by ImagePositionPatient along the normal, {mean:.4} mm apart"
        ));
        if let Some(t) = first.thickness {
            if (t - mean).abs() > 0.01 * mean {
                notes.push(format!(
                    "SliceThickness {t} differs from the distance between slices; the distance is the spacing"
                ));
            }
        }
        mean
    } else if first.frames > 1 && files.len() == 1 {
        notes.push(
            "frames in stored order (no per-frame positions); z spacing from SpacingBetweenSlices or SliceThickness".into(),
        );
        fallback_z().unwrap_or(1.0)
    } else {
        return Err(err(
            origin,
            "the slices carry no ImagePositionPatient and ImageOrientationPatient, so their order is unknown (it is never taken from file names or instance numbers)".into(),
        ));
    };
    // LPS to RAS: negate the first two components.
    let direction = axes.map(|(r, c, n)| {
        let ras = |v: [f64; 3]| [-v[0], -v[1], v[2]];
        [ras(r), ras(c), ras(n)]
    });
    Ok((slices, [xs, ys, z], direction))
}

fn median_gap(along: &[f64]) -> f64 {
    let mut g: Vec<f64> = along.windows(2).map(|w| w[1] - w[0]).collect();
    g.sort_by(f64::total_cmp);
    g[g.len() / 2]
}

/// Orders the slices, decodes their pixel data and stores it in the narrowest type that
/// holds every value exactly.
fn assemble(
    files: Vec<(Header, Option<DefaultDicomObject>)>,
    origin: &Path,
    limit: Option<u64>,
    notes: &mut Vec<String>,
) -> Result<Volume> {
    let (headers, mut objects): (Vec<Header>, Vec<Option<DefaultDicomObject>>) =
        files.into_iter().unzip();
    let (slices, spacing, direction) = geometry(&headers, origin, notes)?;
    let first = &headers[0];
    let dims = [first.cols as usize, first.rows as usize, slices.len()];
    let plane = dims[0] * dims[1];
    // Decoded as f32 first, then narrowed.
    let n = sample_bytes(dims, SampleType::F32, origin)? / 4;
    super::within(4 * n, limit, origin)?;
    let mut values: Vec<f32> = Vec::new();
    values
        .try_reserve_exact(n)
        .map_err(|_| Error::format(origin, format!("{n} samples do not fit in memory")))?;
    values.resize(n, 0.0);
    // Decode file by file (a file's frames may be anywhere in the order).
    let mut syntaxes = Vec::new();
    let mut rescales = Vec::new();
    let mut stored = None;
    for (i, h) in headers.iter().enumerate() {
        let obj = match objects[i].take() {
            Some(o) => o,
            None => open(&h.path)?,
        };
        let uid = obj
            .meta()
            .transfer_syntax()
            .trim_end_matches('\0')
            .to_string();
        let ts_name = match TransferSyntaxRegistry.get(&uid) {
            Some(ts) if ts.can_decode_all() => ts.name().to_string(),
            Some(ts) => {
                return Err(Error::format(
                    &h.path,
                    format!(
                        "its transfer syntax {} ({uid}) is not decoded by this build",
                        ts.name()
                    ),
                ))
            }
            None => {
                return Err(Error::format(
                    &h.path,
                    format!("unknown transfer syntax {uid}"),
                ))
            }
        };
        if !syntaxes.contains(&ts_name) {
            syntaxes.push(ts_name);
        }
        let px = obj
            .decode_pixel_data()
            .map_err(|e| Error::format(&h.path, format!("pixel data: {e}")))?;
        if px.samples_per_pixel() != 1 {
            return Err(Error::format(
                &h.path,
                format!(
                    "{} samples per pixel ({}): only grey images stack into a volume",
                    px.samples_per_pixel(),
                    px.photometric_interpretation().as_str()
                ),
            ));
        }
        if (px.rows(), px.columns(), px.number_of_frames()) != (h.rows, h.cols, h.frames) {
            return Err(Error::format(
                &h.path,
                "the pixel data's size disagrees with Rows, Columns and NumberOfFrames",
            ));
        }
        let bits = (
            px.bits_allocated(),
            px.bits_stored(),
            px.pixel_representation() == dicom_pixeldata::PixelRepresentation::Signed,
        );
        // Checked here: the conversion below asserts on them.
        if !matches!(bits.0, 8 | 16 | 32)
            || bits.1 == 0
            || bits.1 > bits.0
            || px.high_bit() >= bits.0
        {
            return Err(Error::format(
                &h.path,
                format!(
                    "BitsAllocated {}, BitsStored {}, HighBit {}: not a grey image layout",
                    bits.0,
                    bits.1,
                    px.high_bit()
                ),
            ));
        }
        if stored.is_none() {
            stored = Some(bits);
        }
        if let Ok(r) = px.rescale() {
            for r in r {
                let pair = (r.slope, r.intercept);
                if !rescales.contains(&pair) {
                    rescales.push(pair);
                }
            }
        }
        for (z, s) in slices.iter().enumerate().filter(|(_, s)| s.file == i) {
            let v: Vec<f32> = px
                .to_vec_frame(s.frame)
                .map_err(|e| Error::format(&h.path, format!("frame {}: {e}", s.frame)))?;
            if v.len() != plane {
                return Err(Error::format(
                    &h.path,
                    format!("frame {} holds {} pixels, not {plane}", s.frame, v.len()),
                ));
            }
            values[z * plane..(z + 1) * plane].copy_from_slice(&v);
        }
    }
    notes.push(format!("transfer syntax {}", syntaxes.join(", ")));
    let (alloc, bits_stored, signed) = stored.expect("at least one file");
    let from = format!(
        "stored {}{alloc} ({bits_stored} bits used)",
        if signed { "i" } else { "u" }
    );
    let scaled = rescales.iter().any(|&(s, i)| (s, i) != (1.0, 0.0));
    let rescale_note = match rescales.as_slice() {
        [(s, i)] if scaled => format!(", rescaled by slope {s} and intercept {i}"),
        _ if scaled => format!(", rescaled ({} slope/intercept pairs)", rescales.len()),
        _ => String::new(),
    };
    let samples = narrow(values, alloc <= 8 && !signed && !scaled);
    notes.push(format!(
        "{from}{rescale_note}, as {}",
        samples.sample_type().name()
    ));
    let mut vol = Volume::new(dims, spacing, samples)?;
    vol.set_direction(direction);
    vol.set_modality(Some(first.modality.clone()));
    Ok(vol)
}

/// The narrowest stored type that holds every value exactly: i16 when a value is negative
/// (CT), u8 for 8-bit data left as stored, else u16, else f32.
fn narrow(values: Vec<f32>, eight_bit: bool) -> Samples {
    let (mut lo, mut hi, mut integral) = (f32::INFINITY, f32::NEG_INFINITY, true);
    for &v in &values {
        lo = lo.min(v);
        hi = hi.max(v);
        integral &= v.is_finite() && v.fract() == 0.0;
    }
    if !integral {
        return Samples::F32(values.into());
    }
    if eight_bit && lo >= 0.0 && hi <= 255.0 {
        Samples::U8(values.iter().map(|&v| v as u8).collect())
    } else if lo < 0.0 && lo >= i16::MIN as f32 && hi <= i16::MAX as f32 {
        Samples::I16(values.iter().map(|&v| v as i16).collect())
    } else if lo >= 0.0 && hi <= u16::MAX as f32 {
        Samples::U16(values.iter().map(|&v| v as u16).collect())
    } else {
        Samples::F32(values.into())
    }
}
