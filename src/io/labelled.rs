//! Labelled point clouds out: points (x, y, z, metres) with a cluster
//! `label`, as binary PCD (uint32, PCL's `pcl::PointXYZL`) or binary PLY (an
//! int32 vertex property: Open3D skips unsigned ones), chosen by the file's
//! extension, so PCL, Open3D and CloudCompare show the clusters.

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};

/// Write `points` to `path` (`.pcd` or `.ply`).
pub fn write_labelled(path: &Path, points: &[([f32; 3], u32)]) -> Result<()> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let n = points.len();
    let mut out = Vec::with_capacity(512 + 16 * n);
    match ext.as_str() {
        "pcd" => {
            let _ = write!(
                out,
                "# .PCD v0.7 - Point Cloud Data file format (asparagus-vision clusters)\nVERSION 0.7\nFIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
            );
        }
        "ply" => {
            let _ = write!(
                out,
                "ply\nformat binary_little_endian 1.0\ncomment asparagus-vision clusters: label is the cluster (1 = largest)\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nproperty int label\nend_header\n"
            );
        }
        _ => {
            return Err(Error::format(
                path,
                "a labelled cloud is written as .pcd or .ply (by the file's extension)",
            ))
        }
    }
    for (p, l) in points {
        for c in p {
            out.extend_from_slice(&c.to_le_bytes());
        }
        out.extend_from_slice(&l.to_le_bytes());
    }
    std::fs::write(path, out).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The header's end and the records after it.
    fn body(bytes: &[u8], end: &str) -> Vec<([f32; 3], u32)> {
        let at = bytes.windows(end.len()).position(|w| w == end.as_bytes()).unwrap() + end.len();
        bytes[at..]
            .chunks_exact(16)
            .map(|c| {
                let f = |k: usize| f32::from_le_bytes([c[k], c[k + 1], c[k + 2], c[k + 3]]);
                ([f(0), f(4), f(8)], u32::from_le_bytes([c[12], c[13], c[14], c[15]]))
            })
            .collect()
    }

    #[test]
    fn pcd_and_ply_carry_every_point_and_its_label() {
        let pts = vec![([0.5, -1.0, 2.0], 1), ([0.0, 0.25, 1.5], 2), ([1e-3, 7.0, 3.0], 1)];
        let dir = tempfile::tempdir().unwrap();
        let pcd = dir.path().join("c.pcd");
        write_labelled(&pcd, &pts).unwrap();
        let b = std::fs::read(&pcd).unwrap();
        let text = String::from_utf8_lossy(&b[..200]).to_string();
        assert!(
            text.contains("FIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F U") && text.contains("POINTS 3"),
            "{text}"
        );
        assert_eq!(body(&b, "DATA binary\n"), pts);
        // The engine's own reader takes the file (x, y, z) as PCL would.
        let back = crate::io::pcd::read_pcd(&pcd).unwrap();
        assert_eq!(back.points.len(), 3);
        assert_eq!(back.points[1].y, 0.25);
        let ply = dir.path().join("c.PLY");
        write_labelled(&ply, &pts).unwrap();
        let b = std::fs::read(&ply).unwrap();
        assert!(String::from_utf8_lossy(&b[..250]).contains("element vertex 3\n"));
        assert_eq!(body(&b, "end_header\n"), pts);
        assert!(write_labelled(&dir.path().join("c.xyz"), &pts).is_err());
    }
}
