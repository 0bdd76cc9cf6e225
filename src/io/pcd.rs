//! PCD (Point Cloud Data, PCL's format v0.7) reader for `ascii`, `binary` and
//! `binary_compressed` (LZF) data, and a `binary` writer.
//!
//! Only x, y, z are kept (as metres, f32); a point with a non-finite
//! coordinate is invalid (w = 0, xyz = 0), as PCL stores invalid points as
//! NaN in organised clouds. Every error names the file and says which header
//! field, line or byte offset is wrong and what was expected.

use std::io::Write;
use std::path::Path;

use glam::Vec4;

use crate::error::{Error, Result};
use crate::frame::OrganisedCloud;

/// How the point records are stored after the header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PcdData {
    Ascii,
    Binary,
    BinaryCompressed,
}

/// One field of the header (FIELDS / SIZE / TYPE / COUNT).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PcdField {
    pub name: String,
    pub size: usize,
    /// 'F' float, 'I' signed, 'U' unsigned.
    pub kind: char,
    pub count: usize,
}

/// A cloud read from a PCD file.
#[derive(Clone, Debug, PartialEq)]
pub struct PcdCloud {
    pub width: u32,
    /// 1 for an unorganised cloud.
    pub height: u32,
    pub fields: Vec<PcdField>,
    pub data: PcdData,
    /// `width * height` points, row-major; w = 1 valid, 0 invalid.
    pub points: Vec<Vec4>,
}

impl PcdCloud {
    /// True when the cloud has rows and columns (HEIGHT > 1).
    pub fn is_organised(&self) -> bool {
        self.height > 1
    }

    /// Number of valid (finite) points.
    pub fn valid_count(&self) -> usize {
        self.points.iter().filter(|p| p.w > 0.0).count()
    }

    /// The points as an organised cloud (an unorganised one is one row).
    pub fn into_cloud(self) -> OrganisedCloud {
        OrganisedCloud {
            width: self.width,
            height: self.height,
            points: self.points,
        }
    }
}

struct Header {
    fields: Vec<PcdField>,
    width: usize,
    height: usize,
    points: usize,
    /// Bytes of one point's record (every field's SIZE x COUNT).
    record: usize,
    data: PcdData,
    /// Byte offset of the first data byte.
    data_offset: usize,
}

/// Points a cloud may hold unless `ASPARAGUS_MAX_POINTS` says otherwise
/// (16 bytes each in memory: 800 MB).
pub const MAX_POINTS: usize = 50_000_000;
/// Bytes one point's record may take (a few fields with long COUNTs fit).
pub const MAX_RECORD: usize = 1 << 16;
/// LZF turns a 3-byte back reference into at most 264 bytes: no honest
/// `binary_compressed` body expands more than this many times.
const LZF_MAX_RATIO: usize = 90;

/// The largest cloud the readers accept ([`MAX_POINTS`], or `ASPARAGUS_MAX_POINTS`).
pub fn max_points() -> usize {
    std::env::var("ASPARAGUS_MAX_POINTS")
        .ok()
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(MAX_POINTS)
}

/// Read a PCD file.
pub fn read_pcd(path: &Path) -> Result<PcdCloud> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_pcd(path, &bytes)
}

/// Parse PCD bytes; `path` is used in error messages only.
pub fn parse_pcd(path: &Path, bytes: &[u8]) -> Result<PcdCloud> {
    let h = parse_header(path, bytes)?;
    let body = &bytes[h.data_offset..];
    let idx = |name: &str| h.fields.iter().position(|f| f.name == name);
    let (xi, yi, zi) = match (idx("x"), idx("y"), idx("z")) {
        (Some(x), Some(y), Some(z)) => (x, y, z),
        _ => return Err(Error::format(path, "header FIELDS: x, y and z are required")),
    };
    // Sizes were checked against the file and the limits in `parse_header`.
    let mut points = vec![Vec4::ZERO; h.points];
    let rec = h.record;
    let need = rec * h.points;
    match h.data {
        PcdData::Ascii => read_ascii(path, bytes, &h, [xi, yi, zi], &mut points)?,
        PcdData::Binary => {
            if body.len() < need {
                return Err(Error::format(
                    path,
                    format!(
                        "binary data truncated: {} bytes after the header at byte offset {}, but POINTS {} x {rec} bytes per point needs {need}",
                        body.len(),
                        h.data_offset,
                        h.points
                    ),
                ));
            }
            let offs = field_offsets(&h.fields);
            for (i, p) in points.iter_mut().enumerate() {
                let base = i * rec;
                let v = [xi, yi, zi].map(|f| value(&h.fields[f], &body[base + offs[f]..]));
                *p = to_point(v);
            }
        }
        PcdData::BinaryCompressed => {
            if body.len() < 8 {
                return Err(Error::format(
                    path,
                    format!(
                        "binary_compressed data truncated at byte offset {}: expected 8 bytes of sizes, found {}",
                        h.data_offset,
                        body.len()
                    ),
                ));
            }
            let csize = u32::from_le_bytes([body[0], body[1], body[2], body[3]]) as usize;
            let usize_ = u32::from_le_bytes([body[4], body[5], body[6], body[7]]) as usize;
            if usize_ != need {
                return Err(Error::format(
                    path,
                    format!(
                        "binary_compressed: uncompressed size {usize_} (byte offset {}) does not match POINTS {} x {rec} bytes per point = {need}",
                        h.data_offset + 4,
                        h.points
                    ),
                ));
            }
            if body.len() - 8 < csize {
                return Err(Error::format(
                    path,
                    format!(
                        "binary_compressed data truncated: header promises {csize} compressed bytes from byte offset {}, file has {}",
                        h.data_offset + 8,
                        body.len() - 8
                    ),
                ));
            }
            let raw = lzf_decompress(&body[8..8 + csize], usize_).map_err(|e| {
                Error::format(
                    path,
                    format!(
                        "binary_compressed: LZF data starting at byte offset {}: {e}",
                        h.data_offset + 8
                    ),
                )
            })?;
            // Field-major layout: all points' values of field 0, then field 1, …
            let mut start = vec![0usize; h.fields.len()];
            let mut acc = 0;
            for (k, f) in h.fields.iter().enumerate() {
                start[k] = acc;
                acc += f.size * f.count * h.points;
            }
            for (i, p) in points.iter_mut().enumerate() {
                let v = [xi, yi, zi].map(|f| {
                    let fl = &h.fields[f];
                    value(fl, &raw[start[f] + i * fl.size * fl.count..])
                });
                *p = to_point(v);
            }
        }
    }
    Ok(PcdCloud {
        width: h.width as u32,
        height: h.height as u32,
        fields: h.fields,
        data: h.data,
        points,
    })
}

/// A point, or the invalid point when a coordinate is not finite as an f32
/// (NaN, infinite, or beyond f32's range such as 1e39).
fn to_point(v: [f64; 3]) -> Vec4 {
    let p = Vec4::new(v[0] as f32, v[1] as f32, v[2] as f32, 1.0);
    if p.truncate().is_finite() {
        p
    } else {
        Vec4::ZERO
    }
}

fn field_offsets(fields: &[PcdField]) -> Vec<usize> {
    let mut acc = 0;
    fields
        .iter()
        .map(|f| {
            let o = acc;
            acc += f.size * f.count;
            o
        })
        .collect()
}

/// First element of a field, little-endian. The caller guarantees `b` is long enough.
fn value(f: &PcdField, b: &[u8]) -> f64 {
    let mut a = [0u8; 8];
    a[..f.size].copy_from_slice(&b[..f.size]);
    match (f.kind, f.size) {
        ('F', 4) => f32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
        ('F', 8) => f64::from_le_bytes(a),
        ('I', 1) => a[0] as i8 as f64,
        ('I', 2) => i16::from_le_bytes([a[0], a[1]]) as f64,
        ('I', 4) => i32::from_le_bytes([a[0], a[1], a[2], a[3]]) as f64,
        ('I', 8) => i64::from_le_bytes(a) as f64,
        ('U', _) => u64::from_le_bytes(a) as f64,
        _ => f64::NAN, // parse_header admits no other combination
    }
}

fn read_ascii(path: &Path, bytes: &[u8], h: &Header, xyz: [usize; 3], points: &mut [Vec4]) -> Result<()> {
    let text = std::str::from_utf8(&bytes[h.data_offset..]).map_err(|e| {
        Error::format(
            path,
            format!(
                "ascii data is not UTF-8 near byte offset {}",
                h.data_offset + e.valid_up_to()
            ),
        )
    })?;
    // Token position of each field's first element.
    let mut pos = Vec::with_capacity(h.fields.len());
    let mut acc = 0;
    for f in &h.fields {
        pos.push(acc);
        acc += f.count;
    }
    let per_line = acc;
    let header_lines = bytes[..h.data_offset].iter().filter(|&&b| b == b'\n').count();
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    for (i, p) in points.iter_mut().enumerate() {
        let Some((ln, line)) = lines.next() else {
            return Err(Error::format(
                path,
                format!(
                    "ascii data truncated: POINTS {} promised, only {i} point lines found",
                    h.points
                ),
            ));
        };
        let toks: Vec<&str> = line.split_ascii_whitespace().collect();
        if toks.len() != per_line {
            let last = i + 1 == points.len() || !text.ends_with('\n') && text.trim_end().ends_with(line.trim_end());
            let what = if last && toks.len() < per_line {
                "ascii data truncated at "
            } else {
                ""
            };
            return Err(Error::format(
                path,
                format!(
                    "{what}line {}: expected {per_line} values, found {}",
                    header_lines + ln + 1,
                    toks.len()
                ),
            ));
        }
        let mut v = [0.0f64; 3];
        for (k, &f) in xyz.iter().enumerate() {
            let t = toks[pos[f]];
            v[k] = match t.to_ascii_lowercase().as_str() {
                "nan" | "-nan" => f64::NAN,
                _ => t.parse::<f64>().map_err(|_| {
                    Error::format(
                        path,
                        format!(
                            "line {}: field {}: {t:?} is not a number",
                            header_lines + ln + 1,
                            h.fields[f].name
                        ),
                    )
                })?,
            };
        }
        *p = to_point(v);
    }
    Ok(())
}

fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header> {
    let mut offset = 0usize;
    let mut names: Option<Vec<String>> = None;
    let mut sizes: Option<Vec<usize>> = None;
    let mut kinds: Option<Vec<char>> = None;
    let mut counts: Option<Vec<usize>> = None;
    let (mut width, mut height, mut npoints) = (None, None, None);
    let mut line_no = 0;
    loop {
        if offset >= bytes.len() {
            return Err(Error::format(path, "header ends before a DATA line"));
        }
        let end = bytes[offset..]
            .iter()
            .position(|&b| b == b'\n')
            .map(|p| offset + p + 1)
            .unwrap_or(bytes.len());
        line_no += 1;
        let line = std::str::from_utf8(&bytes[offset..end])
            .map_err(|_| Error::format(path, format!("header line {line_no} is not text")))?
            .trim();
        offset = end;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split_ascii_whitespace();
        let key = it.next().unwrap_or("").to_ascii_uppercase();
        let rest: Vec<&str> = it.collect();
        let bad = |what: String| Error::format(path, format!("header line {line_no} ({key}): {what}"));
        let nums = |rest: &[&str]| -> Result<Vec<usize>> {
            rest.iter()
                .map(|t| {
                    t.parse::<usize>()
                        .map_err(|_| bad(format!("{t:?} is not a non-negative integer")))
                })
                .collect()
        };
        match key.as_str() {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" | "COLUMNS" => names = Some(rest.iter().map(|s| s.to_string()).collect()),
            "SIZE" => sizes = Some(nums(&rest)?),
            "COUNT" => counts = Some(nums(&rest)?),
            "TYPE" => {
                let mut v = Vec::new();
                for t in &rest {
                    match t.to_ascii_uppercase().as_str() {
                        "F" => v.push('F'),
                        "I" => v.push('I'),
                        "U" => v.push('U'),
                        _ => return Err(bad(format!("type {t:?} is not F, I or U"))),
                    }
                }
                kinds = Some(v);
            }
            "WIDTH" => width = Some(one(&nums(&rest)?).ok_or_else(|| bad("expected one integer".into()))?),
            "HEIGHT" => height = Some(one(&nums(&rest)?).ok_or_else(|| bad("expected one integer".into()))?),
            "POINTS" => npoints = Some(one(&nums(&rest)?).ok_or_else(|| bad("expected one integer".into()))?),
            "DATA" => {
                let data = match rest.first().map(|s| s.to_ascii_lowercase()).as_deref() {
                    Some("ascii") => PcdData::Ascii,
                    Some("binary") => PcdData::Binary,
                    Some("binary_compressed") => PcdData::BinaryCompressed,
                    other => {
                        return Err(bad(format!(
                            "data kind {other:?}: expected ascii, binary or binary_compressed"
                        )))
                    }
                };
                let names = names.ok_or_else(|| Error::format(path, "header has no FIELDS line"))?;
                let n = names.len();
                let sizes = sizes.ok_or_else(|| Error::format(path, "header has no SIZE line"))?;
                let kinds = kinds.ok_or_else(|| Error::format(path, "header has no TYPE line"))?;
                let counts = counts.unwrap_or_else(|| vec![1; n]);
                for (what, len) in [("SIZE", sizes.len()), ("TYPE", kinds.len()), ("COUNT", counts.len())] {
                    if len != n {
                        return Err(Error::format(
                            path,
                            format!("header {what} has {len} entries but FIELDS has {n}"),
                        ));
                    }
                }
                let mut fields = Vec::with_capacity(n);
                for k in 0..n {
                    let ok = match kinds[k] {
                        'F' => matches!(sizes[k], 4 | 8),
                        _ => matches!(sizes[k], 1 | 2 | 4 | 8),
                    };
                    if !ok || counts[k] == 0 {
                        return Err(Error::format(
                            path,
                            format!(
                                "header field {}: TYPE {} SIZE {} COUNT {} is not a valid combination",
                                names[k], kinds[k], sizes[k], counts[k]
                            ),
                        ));
                    }
                    fields.push(PcdField {
                        name: names[k].clone(),
                        size: sizes[k],
                        kind: kinds[k],
                        count: counts[k],
                    });
                }
                let width = width.ok_or_else(|| Error::format(path, "header has no WIDTH line"))?;
                let height = height.unwrap_or(1);
                let points = npoints.unwrap_or(width.saturating_mul(height));
                if width.checked_mul(height) != Some(points) {
                    return Err(Error::format(
                        path,
                        format!("header: WIDTH {width} x HEIGHT {height} does not equal POINTS {points}"),
                    ));
                }
                let mut rec = 0usize;
                for f in &fields {
                    rec = f
                        .size
                        .checked_mul(f.count)
                        .and_then(|b| rec.checked_add(b))
                        .ok_or_else(|| {
                            Error::format(
                                path,
                                format!(
                                    "header field {}: COUNT {} makes a point's record overflow",
                                    f.name, f.count
                                ),
                            )
                        })?;
                }
                if rec > MAX_RECORD {
                    return Err(Error::format(
                        path,
                        format!("header: a point's record is {rec} bytes; the reader's limit is {MAX_RECORD}"),
                    ));
                }
                // The data cannot hold more points than bytes (ascii: at least 2
                // bytes a point; binary_compressed: LZF's largest expansion).
                let after = bytes.len() - offset;
                let (floor, room) = match data {
                    PcdData::Ascii => (2, after),
                    PcdData::Binary => (rec, after),
                    PcdData::BinaryCompressed => (rec, after.saturating_mul(LZF_MAX_RATIO)),
                };
                if points.saturating_mul(floor) > room {
                    return Err(Error::format(
                        path,
                        format!(
                            "data truncated: header promises POINTS {points}, at least {} bytes, but the {after} bytes after the header at byte offset {offset} hold at most {room}{}",
                            points.saturating_mul(floor),
                            if data == PcdData::BinaryCompressed { format!(" ({LZF_MAX_RATIO}x, LZF's largest expansion)") } else { String::new() }
                        ),
                    ));
                }
                let limit = max_points();
                if points > limit {
                    return Err(Error::format(
                        path,
                        format!("header: POINTS {points} exceeds the reader's limit of {limit} (set ASPARAGUS_MAX_POINTS to raise it)"),
                    ));
                }
                return Ok(Header {
                    fields,
                    width,
                    height,
                    points,
                    record: rec,
                    data,
                    data_offset: offset,
                });
            }
            _ => return Err(bad("unknown header key".into())),
        }
    }
}

fn one(v: &[usize]) -> Option<usize> {
    (v.len() == 1).then(|| v[0])
}

/// LZF decompression (liblzf's format, as PCL writes it) into exactly `expected` bytes.
pub fn lzf_decompress(input: &[u8], expected: usize) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(expected);
    let mut ip = 0;
    while ip < input.len() {
        let ctrl = input[ip] as usize;
        ip += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            if ip + len > input.len() {
                return Err(format!(
                    "literal run of {len} bytes at input offset {} runs past the end",
                    ip - 1
                ));
            }
            if out.len() + len > expected {
                return Err(format!("output exceeds the expected {expected} bytes"));
            }
            out.extend_from_slice(&input[ip..ip + len]);
            ip += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                let Some(&b) = input.get(ip) else {
                    return Err(format!("back reference at input offset {} runs past the end", ip - 1));
                };
                len += b as usize;
                ip += 1;
            }
            let Some(&lo) = input.get(ip) else {
                return Err(format!("back reference at input offset {} runs past the end", ip - 1));
            };
            ip += 1;
            let back = ((ctrl & 0x1f) << 8) + lo as usize + 1;
            if back > out.len() {
                return Err(format!(
                    "back reference {back} bytes before output offset {} points before the start",
                    out.len()
                ));
            }
            len += 2;
            if out.len() + len > expected {
                return Err(format!("output exceeds the expected {expected} bytes"));
            }
            let start = out.len() - back;
            for k in 0..len {
                let b = out[start + k];
                out.push(b);
            }
        }
    }
    if out.len() != expected {
        return Err(format!("decompressed {} bytes, expected {expected}", out.len()));
    }
    Ok(out)
}

/// Write a cloud as PCD `binary` with fields x y z (f32); invalid points as NaN.
pub fn write_pcd_binary(path: &Path, cloud: &OrganisedCloud) -> Result<()> {
    let n = cloud.points.len();
    let mut out = Vec::with_capacity(256 + n * 12);
    let _ = write!(
        out,
        "# .PCD v0.7 - Point Cloud Data file format (asparagus-vision)\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {}\nHEIGHT {}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n",
        cloud.width, cloud.height
    );
    for p in &cloud.points {
        let v = if p.w > 0.0 { [p.x, p.y, p.z] } else { [f32::NAN; 3] };
        for c in v {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    std::fs::write(path, out).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("data/pcl_tutorial_scans")
            .join(name)
    }

    #[test]
    fn reads_the_table_scene_ascii() {
        let c = read_pcd(&data("table_scene_lms400_downsampled.pcd")).unwrap();
        assert_eq!(c.data, PcdData::Ascii);
        assert_eq!(
            c.fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(),
            ["x", "y", "z", "intensity", "distance", "sid"]
        );
        assert_eq!(c.points.len(), 41_049);
        assert_eq!(c.valid_count(), 41_049);
        assert!(!c.is_organised());
    }

    #[test]
    fn reads_the_milk_carton_binary_compressed_organised() {
        let c = read_pcd(&data("milk_cartoon_all_small_clorox.pcd")).unwrap();
        assert_eq!(c.data, PcdData::BinaryCompressed);
        assert_eq!((c.width, c.height), (640, 480));
        assert!(c.is_organised());
        let valid = c.valid_count();
        assert!(valid > 100_000 && valid < 640 * 480, "NaNs are invalid: {valid} valid");
        assert!(c.points.iter().filter(|p| p.w == 0.0).all(|p| *p == Vec4::ZERO));
    }

    #[test]
    fn every_vendored_scan_loads() {
        for e in std::fs::read_dir(data("")).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "pcd") {
                let c = read_pcd(&p).unwrap_or_else(|e| panic!("{e}"));
                assert!(c.valid_count() > 0, "{}", p.display());
            }
        }
    }

    #[test]
    fn binary_round_trip_and_compressed_matches_binary() {
        let c = read_pcd(&data("milk_cartoon_all_small_clorox.pcd")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.pcd");
        let cloud = c.clone().into_cloud();
        write_pcd_binary(&p, &cloud).unwrap();
        let back = read_pcd(&p).unwrap();
        assert_eq!(back.data, PcdData::Binary);
        assert_eq!(back.points, c.points);
    }

    #[test]
    fn truncated_files_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        for name in [
            "table_scene_lms400_downsampled.pcd",
            "milk_cartoon_all_small_clorox.pcd",
        ] {
            let bytes = std::fs::read(data(name)).unwrap();
            for cut in [bytes.len() / 2, bytes.len() - 5000, 40] {
                let p = dir.path().join(format!("cut_{cut}_{name}"));
                std::fs::write(&p, &bytes[..cut]).unwrap();
                let e = read_pcd(&p).unwrap_err().to_string();
                assert!(e.contains(&format!("cut_{cut}_")), "{e}");
                assert!(
                    e.contains("truncated") || e.contains("DATA") || e.contains("promises") || e.contains("LZF"),
                    "{e}"
                );
            }
        }
        // A binary file cut short.
        let cloud = OrganisedCloud {
            width: 3,
            height: 1,
            points: vec![Vec4::new(1.0, 2.0, 3.0, 1.0); 3],
        };
        let p = dir.path().join("short.pcd");
        write_pcd_binary(&p, &cloud).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 5]).unwrap();
        let e = read_pcd(&p).unwrap_err().to_string();
        assert!(
            e.contains("short.pcd") && e.contains("truncated") && e.contains("36"),
            "{e}"
        );
    }

    #[test]
    fn lying_headers_are_errors() {
        let p = Path::new("liar.pcd");
        let hdr = |w: usize, pts: usize| {
            format!("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {w}\nHEIGHT 1\nPOINTS {pts}\nDATA ascii\n1 2 3\n4 5 6\n")
        };
        let e = parse_pcd(p, hdr(2, 3).as_bytes()).unwrap_err().to_string();
        assert!(e.contains("liar.pcd") && e.contains("POINTS 3"), "{e}");
        let e = parse_pcd(p, hdr(5, 5).as_bytes()).unwrap_err().to_string();
        assert!(e.contains("liar.pcd") && e.contains("POINTS 5"), "{e}");
        let e = parse_pcd(p, hdr(1_000_000_000, 1_000_000_000).as_bytes())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("promises POINTS 1000000000") && e.contains("truncated"),
            "{e}"
        );
        let e = parse_pcd(
            p,
            b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("x, y and z"), "{e}");
        let e = parse_pcd(
            p,
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2 3\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("SIZE has 2 entries"), "{e}");
        let e = parse_pcd(
            p,
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA ascii\n1 2 zz\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("line 8") && e.contains("zz"), "{e}");
        // binary_compressed with a lying compressed size
        let mut b =
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nPOINTS 1\nDATA binary_compressed\n".to_vec();
        b.extend_from_slice(&1000u32.to_le_bytes());
        b.extend_from_slice(&12u32.to_le_bytes());
        b.extend_from_slice(&[0u8; 4]);
        let e = parse_pcd(p, &b).unwrap_err().to_string();
        assert!(e.contains("promises 1000 compressed bytes"), "{e}");
    }

    #[test]
    fn missing_file_is_an_error_naming_it() {
        let e = read_pcd(Path::new("/nonexistent/dir/cloud.pcd"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/dir/cloud.pcd"), "{e}");
    }

    #[test]
    fn sizes_that_overflow_or_outgrow_the_file_are_refused_before_allocating() {
        let parse = |b: &[u8]| parse_pcd(Path::new("bomb.pcd"), b).unwrap_err().to_string();
        // SIZE x COUNT wraps the record size round to almost nothing.
        for kind in ["binary", "binary_compressed"] {
            let h = format!("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 4611686018427387902\nWIDTH 3\nDATA {kind}\n");
            let e = parse(h.as_bytes());
            assert!(e.contains("bomb.pcd") && e.contains("record overflow"), "{e}");
        }
        let e = parse(b"VERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 10000\nWIDTH 1\nDATA binary\n");
        assert!(
            e.contains("record is 80016 bytes") && e.contains("limit is 65536"),
            "{e}"
        );
        // 300 million points promised by 94 bytes of binary_compressed data.
        let mut b =
            b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 300000000\nDATA binary_compressed\n".to_vec();
        b.extend([0u8; 16]);
        let e = parse(&b);
        assert!(
            e.contains("POINTS 300000000") && e.contains("LZF's largest expansion"),
            "{e}"
        );
        // More points than the reader takes, in a file that could hold them.
        let mut b = format!(
            "VERSION 0.7\nFIELDS x\nSIZE 1\nTYPE U\nWIDTH {}\nDATA binary\n",
            MAX_POINTS + 1
        )
        .into_bytes();
        b.resize(b.len() + MAX_POINTS + 1, 0);
        let e = parse(&b);
        assert!(
            e.contains("exceeds the reader's limit of 50000000") && e.contains("ASPARAGUS_MAX_POINTS"),
            "{e}"
        );
    }

    #[test]
    fn a_coordinate_beyond_f32_is_an_invalid_point() {
        let b = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nDATA ascii\n1e39 0 1\n1 2 3\n";
        let c = parse_pcd(Path::new("big.pcd"), b).unwrap();
        assert_eq!(c.points[0], Vec4::ZERO);
        assert_eq!(c.points[1], Vec4::new(1.0, 2.0, 3.0, 1.0));
        assert_eq!(c.valid_count(), 1);
    }

    #[test]
    fn lzf_rejects_garbage_without_panicking() {
        for seed in 0u64..200 {
            let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
            let bytes: Vec<u8> = (0..64)
                .map(|_| {
                    s ^= s << 13;
                    s ^= s >> 7;
                    s ^= s << 17;
                    s as u8
                })
                .collect();
            let _ = lzf_decompress(&bytes, 100);
        }
        assert_eq!(lzf_decompress(&[2, b'a', b'b', b'c', 0x20, 2], 6).unwrap(), b"abcabc");
    }
}
