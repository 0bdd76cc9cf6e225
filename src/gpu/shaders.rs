//! The WGSL sources, embedded in the binary, and the tiny `#import` step that
//! pulls shared files (`shaders/common.wgsl`) into a kernel.
//!
//! A line `#import NAME` is replaced by the text of `shaders/NAME.wgsl`, once
//! per kernel however often it is imported (imports may nest).

use crate::error::{Error, Result};

/// Every shader file, by name (file stem). `kernels_tests/shaders.rs` checks
/// this list against the `shaders/` folder and validates each with naga.
pub const SOURCES: &[(&str, &str)] = &[
    ("cluster", include_str!("../../shaders/cluster.wgsl")),
    ("cluster_info", include_str!("../../shaders/cluster_info.wgsl")),
    ("cluster_select", include_str!("../../shaders/cluster_select.wgsl")),
    ("common", include_str!("../../shaders/common.wgsl")),
    ("compact", include_str!("../../shaders/compact.wgsl")),
    ("cp_filter", include_str!("../../shaders/cp_filter.wgsl")),
    ("depth_to_points", include_str!("../../shaders/depth_to_points.wgsl")),
    ("mask_warp", include_str!("../../shaders/mask_warp.wgsl")),
    ("mhm_common", include_str!("../../shaders/mhm_common.wgsl")),
    ("mhm_group", include_str!("../../shaders/mhm_group.wgsl")),
    ("mhm_normals", include_str!("../../shaders/mhm_normals.wgsl")),
    ("mhm_select", include_str!("../../shaders/mhm_select.wgsl")),
    ("moments_reduce", include_str!("../../shaders/moments_reduce.wgsl")),
    ("plane_filter", include_str!("../../shaders/plane_filter.wgsl")),
    ("plane_fit", include_str!("../../shaders/plane_fit.wgsl")),
    ("plane_solve", include_str!("../../shaders/plane_solve.wgsl")),
    ("plane_state", include_str!("../../shaders/plane_state.wgsl")),
    ("ransac_common", include_str!("../../shaders/ransac_common.wgsl")),
    (
        "ransac_hypotheses",
        include_str!("../../shaders/ransac_hypotheses.wgsl"),
    ),
    ("ransac_score", include_str!("../../shaders/ransac_score.wgsl")),
    ("readback", include_str!("../../shaders/readback.wgsl")),
    ("residual", include_str!("../../shaders/residual.wgsl")),
    ("spear_model", include_str!("../../shaders/spear_model.wgsl")),
];

/// The raw text of a shader file.
pub fn raw(name: &str) -> Result<&'static str> {
    SOURCES
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, s)| *s)
        .ok_or_else(|| Error::Gpu(format!("no shader named {name:?} (shaders/{name}.wgsl)")))
}

/// A shader with its `#import`s resolved.
pub fn source(name: &str) -> Result<String> {
    let mut out = String::new();
    let mut seen = Vec::new();
    expand(name, &mut out, &mut seen)?;
    Ok(out)
}

fn expand(name: &str, out: &mut String, seen: &mut Vec<String>) -> Result<()> {
    if seen.iter().any(|s| s == name) {
        return Ok(());
    }
    seen.push(name.to_string());
    for line in raw(name)?.lines() {
        match line.trim().strip_prefix("#import") {
            Some(dep) => expand(dep.trim(), out, seen)?,
            None => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn imports_are_resolved_once() {
        let s = super::source("depth_to_points").unwrap();
        assert!(!s.lines().any(|l| l.trim_start().starts_with("#import")));
        assert_eq!(s.matches("const WG_SIZE").count(), 1);
        assert!(super::source("no_such_kernel").is_err());
    }
}
