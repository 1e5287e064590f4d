//! Reading and writing volume files: raw, VolPack `.den`, NRRD (`.nrrd`, `.nhdr`),
//! MetaImage (`.mhd`, `.mha`), NIfTI, VTK image data (`.vti`), TIFF stacks and DICOM.
//!
//! [`load`] picks the format from explicit raw options, then the extension, then the
//! content; a folder reads as a DICOM series when it holds DICOM files, else as a stack of
//! numbered TIFF or PNG slices. Every size claimed by a header is checked against the bytes present before any
//! sample is decoded, so a lying header gives an error, never a huge allocation or a panic.

mod den;
#[cfg(feature = "dicom")]
mod dicom;
mod header;
mod metaimage;
mod nifti;
mod nrrd;
mod raw;
mod samples;
mod source;
pub use source::MAP_FROM;
mod tiff_stack;
mod vti;

pub use raw::load_raw;

use header::{compress, Compression};
pub use samples::{decode_samples, encode_samples};
use source::Source;

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::volume::{voxel_count, SampleType, Volume};

/// Byte order of multi-byte samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Endian {
    /// Least significant byte first.
    #[default]
    Little,
    /// Most significant byte first.
    Big,
}

impl Endian {
    /// Parses `little` or `big`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "little" | "le" => Ok(Endian::Little),
            "big" | "be" => Ok(Endian::Big),
            _ => Err(Error::invalid(format!(
                "unknown endian '{s}' (expected little or big)"
            ))),
        }
    }
}

/// How to read a headerless raw file.
#[derive(Clone, Debug, PartialEq)]
pub struct RawSpec {
    /// Dimensions (x, y, z).
    pub dims: [usize; 3],
    /// Sample type.
    pub sample_type: SampleType,
    /// Byte order.
    pub endian: Endian,
    /// Bytes to skip before the samples.
    pub header_bytes: u64,
}

/// Options for [`load`].
#[derive(Clone, Debug, Default)]
pub struct LoadOptions {
    /// Read the file as raw with this layout, whatever its extension.
    pub raw: Option<RawSpec>,
    /// Override the file's voxel spacing.
    pub spacing: Option<[f64; 3]>,
    /// The point-data array to read from a `.vti` file that holds several (default: its
    /// `Scalars` attribute's, else the first).
    pub array: Option<String>,
    /// The volume to read from a 4D NIfTI file (default: the first, 0).
    pub frame: Option<usize>,
    /// The DICOM series to read (its SeriesInstanceUID) from a folder that holds several.
    pub series: Option<String>,
    /// Refuse a file whose samples would need more bytes than this, from its header, before
    /// they are read or decompressed (default: no limit beyond the bytes present).
    pub max_memory: Option<u64>,
    /// Map files of at least this many bytes into memory rather than read them (default
    /// [`MAP_FROM`], 64 MiB; `Some(0)` maps every file that can be, `Some(u64::MAX)` none).
    /// Samples of a mapped file stored as this machine stores them are read in place, from
    /// the page cache. A mapped file must not be truncated or written while it is in use.
    pub map_from: Option<u64>,
}

/// The file formats shearwarp reads and writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Headerless samples (needs a [`RawSpec`] to read).
    Raw,
    /// VolPack's `.den` (8-bit only).
    Den,
    /// NRRD with the data attached (`.nrrd`).
    Nrrd,
    /// NRRD header with a detached data file (`.nhdr`).
    Nhdr,
    /// MetaImage header with a separate data file (`.mhd`).
    Mhd,
    /// MetaImage with the data attached (`.mha`).
    Mha,
    /// NIfTI-1 or NIfTI-2: one file (`.nii`, `.nii.gz`) or a header (`.hdr`) beside its
    /// data (`.img`). Written as NIfTI-1, one file.
    Nifti,
    /// VTK XML image data (`.vti`).
    Vti,
    /// A multi-page TIFF, one page a slice (`.tif`, `.tiff`); a folder of numbered TIFF or
    /// PNG slices reads as a stack too. Read only.
    Tiff,
    /// DICOM: a series of single-frame slices (a folder or a list of files) or one
    /// multi-frame file (`.dcm`, or any name with the `DICM` magic). Read only.
    Dicom,
}

impl Format {
    /// The format a path's extension names, if any.
    pub fn from_path(path: &Path) -> Option<Format> {
        let name = path.file_name()?.to_str()?.to_ascii_lowercase();
        if name.ends_with(".nii.gz") {
            return Some(Format::Nifti);
        }
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "raw" | "bin" | "vol" => Format::Raw,
            "den" => Format::Den,
            "nrrd" => Format::Nrrd,
            "nhdr" => Format::Nhdr,
            "mhd" => Format::Mhd,
            "mha" => Format::Mha,
            "nii" | "hdr" => Format::Nifti,
            "vti" => Format::Vti,
            "tif" | "tiff" => Format::Tiff,
            "dcm" | "dicom" => Format::Dicom,
            _ => return None,
        })
    }
}

/// What a file held and how it was read (what `shearwarp info` prints).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FileInfo {
    /// The format read.
    pub format: Option<Format>,
    /// How it was read: the format's version and layout, conversions of the stored sample
    /// type, scaling, and the frame, array or slices picked.
    pub notes: Vec<String>,
}

/// Loads a volume from a file (format from `opts.raw`, the extension, or the content); a
/// folder reads as a stack of numbered slices.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Volume> {
    load_with_info(path, opts).map(|(v, _)| v)
}

/// [`load`], also telling what the file held and how it was read.
pub fn load_with_info(path: &Path, opts: &LoadOptions) -> Result<(Volume, FileInfo)> {
    let mut notes = Vec::new();
    let (vol, format) = if let Some(spec) = &opts.raw {
        (
            raw::load_raw_within(path, spec, opts.max_memory, opts.map_from)?,
            Format::Raw,
        )
    } else if path.is_dir() && folder_has_dicom(path) {
        let files = [path.to_path_buf()];
        (dicom_series(&files, path, opts, &mut notes)?, Format::Dicom)
    } else if path.is_dir() {
        (
            tiff_stack::parse_folder(path, opts.max_memory, &mut notes)?,
            Format::Tiff,
        )
    } else {
        // A big file is mapped, not read: what is not samples is parsed from the page cache,
        // and samples stored as this machine stores them are read in place.
        let map_from = opts.map_from.unwrap_or(source::MAP_FROM);
        let input = source::Input::open(path, map_from).map_err(|e| Error::io(path, e))?;
        let src = input.source(map_from);
        let bytes = src.bytes;
        let format = Format::from_path(path).or_else(|| sniff(bytes));
        let vol = match format {
            Some(Format::Raw) | None => return Err(Error::UnknownFormat { path: path.into() }),
            Some(Format::Vti) => vti::parse_vti(
                src,
                path,
                opts.array.as_deref(),
                opts.max_memory,
                &mut notes,
            )?,
            Some(Format::Nifti) => {
                nifti::parse_nifti(src, path, opts.frame, opts.max_memory, &mut notes)?
            }
            Some(Format::Tiff) => tiff_stack::parse_tiff(bytes, path, opts.max_memory, &mut notes)?,
            Some(Format::Dicom) => dicom_file(bytes, path, opts.max_memory, &mut notes)?,
            Some(f) => decode_within(src, f, path, opts.max_memory)?,
        };
        (vol, format.expect("a format"))
    };
    finish(vol, format, opts, notes)
}

/// Loads one DICOM series from the files given (folders among them are searched), with
/// what was read. The slices are ordered by their positions, not by the order given.
pub fn load_files_with_info(paths: &[PathBuf], opts: &LoadOptions) -> Result<(Volume, FileInfo)> {
    let origin = match paths {
        [] => return Err(Error::invalid("no files given")),
        [one] => one.clone(),
        [first, ..] => first.parent().unwrap_or(Path::new(".")).to_path_buf(),
    };
    if let [one] = paths {
        return load_with_info(one, opts);
    }
    let mut notes = Vec::new();
    let vol = dicom_series(paths, &origin, opts, &mut notes)?;
    finish(vol, Format::Dicom, opts, notes)
}

/// The spacing override and the orientation note, for every format.
fn finish(
    mut vol: Volume,
    format: Format,
    opts: &LoadOptions,
    mut notes: Vec<String>,
) -> Result<(Volume, FileInfo)> {
    if let Some(s) = opts.spacing {
        vol.set_spacing(s)?;
        notes.push("spacing given, the file's replaced".into());
    }
    if let Some(d) = vol.direction() {
        notes.push(format!(
            "orientation {}",
            crate::volume::anatomical_letters(&d)
        ));
    }
    let info = FileInfo {
        format: Some(format),
        notes,
    };
    Ok((vol, info))
}

/// Decodes a volume from bytes in memory in the given format (not raw). `path` names the
/// source in errors and locates detached data files.
pub fn decode(bytes: &[u8], format: Format, path: &Path) -> Result<Volume> {
    decode_within(Source::memory(bytes), format, path, None)
}

fn decode_within(src: Source, format: Format, path: &Path, limit: Option<u64>) -> Result<Volume> {
    let notes = &mut Vec::new();
    let bytes = src.bytes;
    match format {
        Format::Den => den::parse_den(src, path),
        Format::Nrrd | Format::Nhdr => nrrd::parse_nrrd(src, path, limit),
        Format::Mhd | Format::Mha => metaimage::parse_mhd(src, path, limit),
        Format::Nifti => nifti::parse_nifti(src, path, None, limit, notes),
        Format::Vti => vti::parse_vti(src, path, None, limit, notes),
        Format::Tiff => tiff_stack::parse_tiff(bytes, path, limit, notes),
        Format::Dicom => dicom_file(bytes, path, limit, notes),
        Format::Raw => Err(Error::format(path, "raw data needs explicit dimensions")),
    }
}

#[cfg(feature = "dicom")]
fn folder_has_dicom(dir: &Path) -> bool {
    dicom::folder_has_dicom(dir)
}

#[cfg(not(feature = "dicom"))]
fn folder_has_dicom(_dir: &Path) -> bool {
    false
}

#[cfg(feature = "dicom")]
fn dicom_file(
    bytes: &[u8],
    path: &Path,
    limit: Option<u64>,
    notes: &mut Vec<String>,
) -> Result<Volume> {
    dicom::parse_dicom(bytes, path, limit, notes)
}

#[cfg(feature = "dicom")]
fn dicom_series(
    paths: &[PathBuf],
    origin: &Path,
    opts: &LoadOptions,
    notes: &mut Vec<String>,
) -> Result<Volume> {
    dicom::parse_series(paths, origin, opts, notes)
}

#[cfg(not(feature = "dicom"))]
fn dicom_file(
    _bytes: &[u8],
    path: &Path,
    _limit: Option<u64>,
    _notes: &mut Vec<String>,
) -> Result<Volume> {
    Err(no_dicom(path))
}

#[cfg(not(feature = "dicom"))]
fn dicom_series(
    _paths: &[PathBuf],
    origin: &Path,
    _opts: &LoadOptions,
    _notes: &mut Vec<String>,
) -> Result<Volume> {
    Err(no_dicom(origin))
}

#[cfg(not(feature = "dicom"))]
fn no_dicom(path: &Path) -> Error {
    Error::format(
        path,
        "DICOM is not read by this build (shearwarp built without its `dicom` feature)",
    )
}

fn sniff(bytes: &[u8]) -> Option<Format> {
    if bytes.starts_with(b"NRRD") {
        return Some(Format::Nrrd);
    }
    if nifti::looks_like(&nifti::probe(bytes)) {
        return Some(Format::Nifti);
    }
    if vti::looks_like(bytes) {
        return Some(Format::Vti);
    }
    if tiff_stack::looks_like(bytes) {
        return Some(Format::Tiff);
    }
    if bytes.get(128..132) == Some(b"DICM") {
        return Some(Format::Dicom);
    }
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(256)]);
    if head.contains("NDims") || head.starts_with("ObjectType") {
        return Some(Format::Mha);
    }
    if bytes.len() >= 62 && (bytes[..2] == [1, 0] || bytes[..2] == [0, 1]) {
        return Some(Format::Den);
    }
    None
}

/// Refuses samples that would need more than `limit` bytes, before they are allocated.
pub(super) fn within(need: usize, limit: Option<u64>, path: &Path) -> Result<()> {
    match limit {
        Some(limit) if need as u64 > limit => Err(Error::TooLarge {
            what: format!("the samples of {}", path.display()),
            need: need as u64,
            limit,
        }),
        _ => Ok(()),
    }
}

pub(super) fn sample_bytes(dims: [usize; 3], t: SampleType, path: &Path) -> Result<usize> {
    let n = voxel_count(dims).map_err(|e| Error::format(path, e.to_string()))?;
    n.checked_mul(t.size()).ok_or_else(|| {
        Error::format(
            path,
            format!(
                "{}x{}x{} {} samples overflow the address space",
                dims[0],
                dims[1],
                dims[2],
                t.name()
            ),
        )
    })
}

pub(super) fn check_dims(dims: [usize; 3], path: &Path) -> Result<()> {
    if dims.contains(&0) {
        return Err(Error::format(
            path,
            format!(
                "dimensions must be positive, header says {}x{}x{}",
                dims[0], dims[1], dims[2]
            ),
        ));
    }
    Ok(())
}

/// Options for [`save`].
#[derive(Clone, Copy, Debug, Default)]
pub struct SaveOptions {
    /// Byte order for multi-byte samples.
    pub endian: Endian,
    /// Gzip the data (NRRD) or zlib it (MetaImage).
    pub compress: bool,
}

/// Writes a volume in the format its extension names. `.nhdr` and `.mhd` write their data
/// beside the header as `<stem>.raw` (or `.raw.gz`). Every file is written to a temporary
/// name and renamed into place.
pub fn save(vol: &Volume, path: &Path, opts: SaveOptions) -> Result<()> {
    let format = Format::from_path(path).ok_or_else(|| {
        Error::invalid(format!(
            "cannot tell the output format of {}: use .raw, .den, .nrrd, .nhdr, .mhd, .mha, .nii, .nii.gz or .vti",
            path.display()
        ))
    })?;
    let data = || -> Result<Vec<u8>> {
        let raw = encode_samples(vol.samples(), opts.endian);
        let comp = match (opts.compress, format) {
            (false, _) => return Ok(raw),
            (true, Format::Mhd | Format::Mha) => Compression::Zlib,
            (true, _) => Compression::Gzip,
        };
        compress(&raw, comp).map_err(|e| Error::io(path, e))
    };
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("volume")
        .to_string();
    let side_name = format!("{stem}.raw{}", if opts.compress { ".gz" } else { "" });
    let side = path.with_file_name(&side_name);
    let nrrd_header = || nrrd::header(vol, opts.endian, opts.compress);
    let mhd_header = |file: &str| metaimage::header(vol, opts.endian, opts.compress, file);
    let write = crate::files::write_atomic;
    match format {
        Format::Raw => write(path, &encode_samples(vol.samples(), opts.endian)),
        Format::Den => write(path, &den::den_bytes(vol)?),
        Format::Nrrd => {
            let mut out = nrrd_header().into_bytes();
            out.push(b'\n');
            out.extend(data()?);
            write(path, &out)
        }
        Format::Nhdr => {
            write(&side, &data()?)?;
            write(
                path,
                format!("{}data file: {side_name}\n", nrrd_header()).as_bytes(),
            )
        }
        Format::Mhd => {
            write(&side, &data()?)?;
            write(path, mhd_header(&side_name).as_bytes())
        }
        Format::Mha => {
            let mut out = mhd_header("LOCAL").into_bytes();
            out.extend(data()?);
            write(path, &out)
        }
        Format::Vti => write(path, &vti::vti_bytes(vol, opts.compress)?),
        Format::Tiff | Format::Dicom => Err(Error::invalid(
            "TIFF stacks and DICOM are read, not written: save as .nii, .nrrd, .mha or .vti",
        )),
        Format::Nifti => {
            let name = path.to_string_lossy().to_ascii_lowercase();
            if name.ends_with(".hdr") {
                return Err(Error::invalid(
                    "NIfTI is written as one file: use a .nii or .nii.gz name",
                ));
            }
            let bytes = nifti::nifti_bytes(vol);
            if name.ends_with(".gz") || opts.compress {
                write(
                    path,
                    &compress(&bytes, Compression::Gzip).map_err(|e| Error::io(path, e))?,
                )
            } else {
                write(path, &bytes)
            }
        }
    }
}
