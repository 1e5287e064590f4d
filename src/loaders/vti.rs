//! VTK XML image data (`.vti`), as ParaView and PyVista write it: one piece, one point-data
//! array of one component, in ascii, inline base64 binary, or appended (raw or base64) data,
//! optionally zlib-compressed; UInt8, Int8, UInt16, Int16, Float32 and Float64 (Int8 is read
//! as i16, Float64 as f32). The spacing and extent come from the `ImageData` element; with
//! several point-data arrays, the one named (`LoadOptions::array`), else the `Scalars`
//! attribute's, else the first.
//!
//! The XML before `<AppendedData` is parsed as XML (raw appended data is not text); the
//! appended bytes are read from after its `_` marker. Every size a block header claims is
//! checked against the bytes present before anything is decompressed or allocated.

use std::borrow::Cow;
use std::io::Read;
use std::path::Path;

use base64::Engine;

use super::header::{parse_list, Compression};
use super::samples::{Decoder, Stored};
use super::source::Source;
use super::{check_dims, sample_bytes, Endian};
use crate::error::{Error, Result};
use crate::volume::{Direction, SampleType, Samples, Volume};

/// Whether a file's first bytes start a VTK XML image-data file.
pub(super) fn looks_like(bytes: &[u8]) -> bool {
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(512)]);
    head.contains("<VTKFile") && head.contains("ImageData")
}

/// Reads a `.vti` file; `array` names the point-data array to read. How it was read goes to
/// `notes`.
pub(super) fn parse_vti(
    src: Source,
    path: &Path,
    array: Option<&str>,
    limit: Option<u64>,
    notes: &mut Vec<String>,
) -> Result<Volume> {
    let bytes = src.bytes;
    let err = |m: String| Error::format(path, m);
    // The XML part: up to the appended data, whose raw bytes are not text.
    let (xml_end, appended) = match find(bytes, b"<AppendedData") {
        Some(i) => {
            let open_end = find(&bytes[i..], b">")
                .map(|e| i + e + 1)
                .ok_or_else(|| err("VTK AppendedData element is not closed".into()))?;
            let tag = String::from_utf8_lossy(&bytes[i..open_end]).into_owned();
            let mark = find(&bytes[open_end..], b"_")
                .ok_or_else(|| err("VTK AppendedData has no '_' marker".into()))?;
            (i, Some((tag, &bytes[open_end + mark + 1..])))
        }
        None => (bytes.len(), None),
    };
    let text = std::str::from_utf8(&bytes[..xml_end])
        .map_err(|_| err("VTK XML is not UTF-8 text".into()))?;
    let mut text = text.trim_end().to_string();
    if appended.is_some() {
        text.push_str("</VTKFile>");
    }
    let doc = roxmltree::Document::parse(&text)
        .map_err(|e| err(format!("VTK XML does not parse: {e}")))?;
    let root = doc.root_element();
    if root.tag_name().name() != "VTKFile" || root.attribute("type") != Some("ImageData") {
        return Err(err(
            "not a VTK ImageData file (VTKFile type=\"ImageData\")".into()
        ));
    }
    let endian = match root.attribute("byte_order") {
        None | Some("LittleEndian") => Endian::Little,
        Some("BigEndian") => Endian::Big,
        Some(o) => {
            return Err(err(format!(
                "VTK byte_order '{o}' is neither LittleEndian nor BigEndian"
            )))
        }
    };
    let header64 = match root.attribute("header_type") {
        None | Some("UInt32") => false,
        Some("UInt64") => true,
        Some(o) => {
            return Err(err(format!(
                "VTK header_type '{o}' is neither UInt32 nor UInt64"
            )))
        }
    };
    let zlib = match root.attribute("compressor") {
        None | Some("") => false,
        Some("vtkZLibDataCompressor") => true,
        Some(o) => {
            return Err(err(format!(
                "VTK compressor '{o}' is not supported (vtkZLibDataCompressor is read)"
            )))
        }
    };
    let image = child(root, "ImageData").ok_or_else(|| err("VTK file has no ImageData".into()))?;
    let pieces: Vec<_> = image
        .children()
        .filter(|n| n.has_tag_name("Piece"))
        .collect();
    let piece = match pieces.as_slice() {
        [p] => *p,
        [] => return Err(err("VTK ImageData has no Piece".into())),
        _ => {
            return Err(err(format!(
                "VTK ImageData has {} pieces; one is read",
                pieces.len()
            )))
        }
    };
    let extent = piece
        .attribute("Extent")
        .or_else(|| image.attribute("WholeExtent"))
        .ok_or_else(|| err("VTK Piece has no Extent".into()))?;
    let e: Vec<i64> = numbers(extent, "Extent", path)?;
    let dims = match e.as_slice() {
        [x0, x1, y0, y1, z0, z1] if x1 >= x0 && y1 >= y0 && z1 >= z0 => {
            [x1 - x0 + 1, y1 - y0 + 1, z1 - z0 + 1].map(|d| d as usize)
        }
        _ => {
            return Err(err(format!(
                "VTK Extent '{extent}' is not six ordered bounds"
            )))
        }
    };
    check_dims(dims, path)?;
    let spacing = match image.attribute("Spacing") {
        None => [1.0; 3],
        Some(s) => {
            let v: Vec<f64> = numbers(s, "Spacing", path)?;
            <[f64; 3]>::try_from(v)
                .map_err(|_| err(format!("VTK Spacing '{s}' is not three numbers")))?
                .map(|x| {
                    if x.is_finite() && x != 0.0 {
                        x.abs()
                    } else {
                        1.0
                    }
                })
        }
    };
    // Index to world: Direction (row-major) times the spacing; its columns are where the
    // voxel axes point. VTK's world axes are taken as RAS.
    let direction = match image.attribute("Direction") {
        None => None,
        Some(s) => {
            let m: Vec<f64> = numbers(s, "Direction", path)?;
            let m = <[f64; 9]>::try_from(m)
                .map_err(|_| err(format!("VTK Direction '{s}' is not nine numbers")))?;
            let d: Direction = std::array::from_fn(|c| [m[c], m[3 + c], m[6 + c]]);
            (d != [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).then_some(d)
        }
    };
    let point_data = child(piece, "PointData")
        .ok_or_else(|| err("VTK Piece has no PointData (cell data is not read)".into()))?;
    let arrays: Vec<_> = point_data
        .children()
        .filter(|n| n.has_tag_name("DataArray"))
        .collect();
    let names: Vec<&str> = arrays
        .iter()
        .map(|a| a.attribute("Name").unwrap_or(""))
        .collect();
    let wanted = array.or_else(|| point_data.attribute("Scalars"));
    let node = match wanted {
        Some(w) => arrays
            .iter()
            .find(|a| a.attribute("Name") == Some(w))
            .ok_or_else(|| {
                err(format!(
                    "VTK point data has no array '{w}' (it has: {})",
                    names.join(", ")
                ))
            })?,
        None => arrays
            .first()
            .ok_or_else(|| err("VTK PointData has no DataArray".into()))?,
    };
    let name = node.attribute("Name").unwrap_or("");
    let comps = node.attribute("NumberOfComponents").unwrap_or("1");
    if comps != "1" {
        return Err(err(format!(
            "VTK array '{name}' has {comps} components; only scalar arrays are read"
        )));
    }
    let ty = node.attribute("type").unwrap_or("");
    let stored = match ty {
        "UInt8" => Stored::As(SampleType::U8),
        "Int8" => Stored::I8,
        "UInt16" => Stored::As(SampleType::U16),
        "Int16" => Stored::As(SampleType::I16),
        "Float32" => Stored::As(SampleType::F32),
        "Float64" => Stored::F64,
        o => {
            return Err(err(format!(
                "unsupported VTK array type '{o}' (UInt8, Int8, UInt16, Int16, Float32 and \
                 Float64 are read)"
            )))
        }
    };
    let width = stored.width();
    let need = sample_bytes(dims, SampleType::U8, path)?
        .checked_mul(width)
        .ok_or_else(|| err("VTK extent overflows the address space".into()))?;
    super::within(need, limit, path)?;
    let format = node.attribute("format").unwrap_or("ascii");
    notes.push(format!(
        "VTK ImageData, array '{name}' (point data: {}), {format}{}",
        names.join(", "),
        if zlib && format != "ascii" {
            ", zlib"
        } else {
            ""
        }
    ));
    match ty {
        "Int8" => notes.push("stored as Int8, read as i16".into()),
        "Float64" => notes.push("stored as Float64, read as f32".into()),
        _ => {}
    }
    let blocks = Blocks {
        header64,
        endian,
        zlib,
        stored,
        src,
        path,
    };
    let raw = match format {
        "ascii" => {
            return ascii(
                node.text().unwrap_or(""),
                ty,
                dims,
                spacing,
                need / width,
                path,
            )
        }
        "binary" => blocks.base64(node.text().unwrap_or(""), need)?,
        "appended" => {
            let (tag, data) = appended.ok_or_else(|| {
                err(format!(
                    "VTK array '{name}' is appended, but the file has no AppendedData"
                ))
            })?;
            let offset: usize = node
                .attribute("offset")
                .unwrap_or("0")
                .trim()
                .parse()
                .map_err(|_| err(format!("VTK array '{name}' has no valid offset")))?;
            if tag.contains("encoding=\"base64\"") {
                let text = String::from_utf8_lossy(data);
                let text = text.split('<').next().unwrap_or("");
                let rest = text.get(offset..).ok_or_else(|| {
                    err(format!(
                        "VTK array offset {offset} is past the appended data"
                    ))
                })?;
                blocks.base64(rest, need)?
            } else {
                let rest = data.get(offset..).ok_or_else(|| {
                    err(format!(
                        "VTK array offset {offset} is past the appended data"
                    ))
                })?;
                blocks.raw(rest, need)?
            }
        }
        o => {
            return Err(err(format!(
                "VTK array format '{o}' is not ascii, binary or appended"
            )))
        }
    };
    let samples = match (raw, stored) {
        (Raw::Samples(s), _) => s,
        // Uncompressed appended data are the file's own bytes: read in place when stored as
        // this machine stores them, else decoded a chunk at a time.
        (Raw::Bytes(raw), Stored::As(t)) => src.samples(&raw, t, endian),
        (Raw::Bytes(raw), _) => src.decode(&raw, stored, endian),
    };
    let mut vol = Volume::new(dims, spacing, samples)?;
    vol.set_direction(direction);
    Ok(vol)
}

/// How a file's binary blocks are laid out: its header integers' width and byte order, and
/// whether the data are zlib-compressed.
struct Blocks<'a> {
    header64: bool,
    endian: Endian,
    zlib: bool,
    /// How the samples are stored: zlib blocks are decoded as they are decompressed.
    stored: Stored,
    /// The file: a mapped file's pages are released behind each compressed block.
    src: Source<'a>,
    path: &'a Path,
}

/// An array's data: its bytes (borrowed from the file when uncompressed), or samples
/// decoded block by block.
enum Raw<'b> {
    Bytes(Cow<'b, [u8]>),
    Samples(Samples),
}

impl Blocks<'_> {
    fn err(&self, m: impl Into<String>) -> Error {
        Error::format(self.path, m.into())
    }

    /// The header integer at `i` of `b`.
    fn int(&self, b: &[u8], i: usize) -> Option<u64> {
        let w = if self.header64 { 8 } else { 4 };
        let mut a = [0u8; 8];
        a[..w].copy_from_slice(b.get(i * w..(i + 1) * w)?);
        if self.endian == Endian::Big {
            a[..w].reverse();
        }
        Some(u64::from_le_bytes(a))
    }

    /// How many header integers precede the data: 1 (its byte count), or with compression
    /// 3 + the block count (the block count, the block size, the last block's size and each
    /// block's compressed size). `first` holds the header's first integer.
    fn header_ints(&self, first: u64) -> Result<usize> {
        if !self.zlib {
            return Ok(1);
        }
        usize::try_from(first)
            .ok()
            .and_then(|n| n.checked_add(3))
            .filter(|&n| n < 1 << 28)
            .ok_or_else(|| self.err(format!("VTK block count {first} is not plausible")))
    }

    /// Inline or appended base64: the header and the data, each encoded on its own.
    fn base64(&self, text: &str, need: usize) -> Result<Raw<'static>> {
        let clean: String = text.chars().filter(|c| !c.is_whitespace()).collect();
        let w: usize = if self.header64 { 8 } else { 4 };
        let dec = |s: &str| {
            base64::engine::general_purpose::STANDARD
                .decode(s)
                .map_err(|e| self.err(format!("VTK base64 data does not decode: {e}")))
        };
        // The first integer, from the first base64 group(s) that hold it.
        let first_chars = w.div_ceil(3) * 4;
        let first = dec(clean
            .get(..first_chars)
            .ok_or_else(|| self.err("VTK binary data is empty"))?)?;
        let n = self.header_ints(
            self.int(&first, 0)
                .ok_or_else(|| self.err("VTK header is short"))?,
        )?;
        let header_chars = (n * w).div_ceil(3) * 4;
        let header = dec(clean
            .get(..header_chars)
            .ok_or_else(|| self.err("VTK block header is truncated"))?)?;
        let body = dec(&clean[header_chars..])?;
        Ok(match self.blocks(&header, &body, need)? {
            Raw::Bytes(b) => Raw::Bytes(Cow::Owned(b.into_owned())),
            Raw::Samples(s) => Raw::Samples(s),
        })
    }

    /// Appended raw: the header, then the data.
    fn raw<'b>(&self, data: &'b [u8], need: usize) -> Result<Raw<'b>> {
        let w = if self.header64 { 8 } else { 4 };
        let first = self
            .int(data, 0)
            .ok_or_else(|| self.err("VTK appended data is truncated"))?;
        let n = self.header_ints(first)?;
        let header = data
            .get(..n * w)
            .ok_or_else(|| self.err("VTK block header is truncated"))?;
        self.blocks(header, &data[n * w..], need)
    }

    /// The samples from a header and the bytes after it: `need` bytes, uncompressed or the
    /// zlib blocks decompressed, each checked against the sizes the header gives (the
    /// uncompressed data borrowed).
    fn blocks<'b>(&self, header: &[u8], body: &'b [u8], need: usize) -> Result<Raw<'b>> {
        let int = |i: usize| {
            self.int(header, i)
                .ok_or_else(|| self.err("VTK block header is truncated"))
        };
        if !self.zlib {
            let n = int(0)?;
            if n != need as u64 {
                return Err(self.err(format!(
                    "VTK array holds {n} bytes, its extent and type need {need}"
                )));
            }
            return body
                .get(..need)
                .map(|b| Raw::Bytes(Cow::Borrowed(b)))
                .ok_or_else(|| {
                    self.err(format!(
                        "VTK data is truncated: {need} bytes needed, {} present",
                        body.len()
                    ))
                });
        }
        let (count, size, last) = (int(0)? as usize, int(1)?, int(2)?);
        let last = if last == 0 { size } else { last };
        let total = (count as u64)
            .saturating_sub(1)
            .saturating_mul(size)
            .saturating_add(if count > 0 { last } else { 0 });
        if total != need as u64 {
            return Err(self.err(format!(
                "VTK compressed blocks hold {total} bytes, the extent and type need {need}"
            )));
        }
        // Each block decoded into the samples as it is decompressed (one block's bytes at a
        // time beside them).
        let mut decoder = Decoder::of(self.stored, need / self.stored.width(), self.endian);
        let mut block = Vec::new();
        let mut at = 0usize;
        for b in 0..count {
            let c =
                usize::try_from(int(3 + b)?).map_err(|_| self.err("VTK block size overflows"))?;
            let end = at
                .checked_add(c)
                .filter(|&e| e <= body.len())
                .ok_or_else(|| self.err(format!("VTK compressed block {b} runs past the data")))?;
            let want = if b + 1 == count { last } else { size };
            block.clear();
            flate2::read::ZlibDecoder::new(&body[at..end])
                .take(want + 1)
                .read_to_end(&mut block)
                .map_err(|e| self.err(format!("corrupt zlib block {b}: {e}")))?;
            if block.len() as u64 != want {
                return Err(self.err(format!(
                    "VTK block {b} decompresses to {} bytes, the header says {want}",
                    block.len()
                )));
            }
            decoder.push(&block);
            self.src.release(&body[at..end]);
            at = end;
        }
        Ok(Raw::Samples(decoder.finish()))
    }
}

/// An ascii array: whitespace-separated numbers.
fn ascii(
    text: &str,
    ty: &str,
    dims: [usize; 3],
    spacing: [f64; 3],
    n: usize,
    path: &Path,
) -> Result<Volume> {
    let v: Vec<f64> = numbers(text, "ascii DataArray", path)?;
    if v.len() != n {
        return Err(Error::format(
            path,
            format!(
                "VTK ascii array holds {} values, its extent needs {n}",
                v.len()
            ),
        ));
    }
    let samples = match ty {
        "UInt8" => Samples::U8(v.iter().map(|&x| x as u8).collect()),
        "Int8" | "Int16" => Samples::I16(v.iter().map(|&x| x as i16).collect()),
        "UInt16" => Samples::U16(v.iter().map(|&x| x as u16).collect()),
        _ => Samples::F32(v.iter().map(|&x| x as f32).collect()),
    };
    Volume::new(dims, spacing, samples)
}

/// Whitespace-separated numbers of a field, errors naming it.
fn numbers<T: std::str::FromStr>(s: &str, what: &str, path: &Path) -> Result<Vec<T>> {
    parse_list(s, &format!("VTK {what}"), path)
}

fn child<'a, 'i>(n: roxmltree::Node<'a, 'i>, name: &str) -> Option<roxmltree::Node<'a, 'i>> {
    n.children().find(|c| c.has_tag_name(name))
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// A `.vti` file holding `vol`: one point-data array `scalars`, appended raw (little endian,
/// UInt64 headers), as one zlib block when `compress`.
pub(super) fn vti_bytes(vol: &Volume, compress: bool) -> Result<Vec<u8>> {
    let d = vol.dims();
    let s = vol.spacing();
    let ty = match vol.sample_type() {
        SampleType::U8 => "UInt8",
        SampleType::U16 => "UInt16",
        SampleType::I16 => "Int16",
        SampleType::F32 => "Float32",
    };
    let data = super::samples::encode_samples(vol.samples(), Endian::Little);
    let extent = format!("0 {} 0 {} 0 {}", d[0] - 1, d[1] - 1, d[2] - 1);
    // Row-major, its columns the axes' directions (as read).
    let direction = vol.direction().map_or(String::new(), |m| {
        let rows: Vec<String> = (0..9).map(|i| m[i % 3][i / 3].to_string()).collect();
        format!(" Direction=\"{}\"", rows.join(" "))
    });
    let mut out = format!(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\"{}>\n  <ImageData WholeExtent=\"{extent}\" Origin=\"0 0 0\" Spacing=\"{} {} {}\"{direction}>\n    <Piece Extent=\"{extent}\">\n      <PointData Scalars=\"scalars\">\n        <DataArray type=\"{ty}\" Name=\"scalars\" format=\"appended\" offset=\"0\"/>\n      </PointData>\n    </Piece>\n  </ImageData>\n  <AppendedData encoding=\"raw\">\n   _",
        if compress { " compressor=\"vtkZLibDataCompressor\"" } else { "" },
        s[0], s[1], s[2]
    )
    .into_bytes();
    if compress {
        let z = super::header::compress(&data, Compression::Zlib)
            .map_err(|e| Error::invalid(format!("zlib compression failed: {e}")))?;
        for v in [1, data.len() as u64, data.len() as u64, z.len() as u64] {
            out.extend(v.to_le_bytes());
        }
        out.extend(z);
    } else {
        out.extend((data.len() as u64).to_le_bytes());
        out.extend(data);
    }
    out.extend(b"\n  </AppendedData>\n</VTKFile>\n");
    Ok(out)
}
