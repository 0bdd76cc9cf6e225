//! Every Rust struct the GPU reads (`asparagus_vision::layout::all`) has the
//! same size, field names, offsets and field sizes as its WGSL twin, as naga
//! lays it out. A deliberately wrong struct proves the check can fail.

use asparagus_vision::layout::{self, FieldLayout, StructLayout};

/// Compare one Rust layout with the struct of the same name in its shader.
pub fn check(s: &StructLayout) -> Result<(), String> {
    let module = crate::shaders::validate(s.shader)?;
    let mut lay = naga::proc::Layouter::default();
    lay.update(module.to_ctx()).map_err(|e| format!("{e:?}"))?;
    let (handle, ty) = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(s.name))
        .ok_or_else(|| format!("struct {} not found in shaders/{}.wgsl", s.name, s.shader))?;
    let naga::TypeInner::Struct { members, span } = &ty.inner else {
        return Err(format!("{} is not a struct in shaders/{}.wgsl", s.name, s.shader));
    };
    let mut errs = Vec::new();
    if *span as usize != s.size {
        errs.push(format!("size: Rust {} bytes, WGSL {} bytes", s.size, span));
    }
    let _ = handle;
    if members.len() != s.fields.len() {
        errs.push(format!("field count: Rust {}, WGSL {}", s.fields.len(), members.len()));
    }
    for (r, m) in s.fields.iter().zip(members) {
        let wname = m.name.as_deref().unwrap_or("?");
        let wsize = lay[m.ty].size as usize;
        if r.name != wname || r.offset != m.offset as usize || r.size != wsize {
            errs.push(format!(
                "field: Rust {} @ {} ({} bytes), WGSL {} @ {} ({} bytes)",
                r.name, r.offset, r.size, wname, m.offset, wsize
            ));
        }
    }
    if errs.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{} (shaders/{}.wgsl) drifted:\n  {}",
            s.name,
            s.shader,
            errs.join("\n  ")
        ))
    }
}

#[test]
fn every_shared_struct_matches_its_wgsl_twin() {
    let all = layout::all();
    assert!(!all.is_empty());
    for s in &all {
        check(s).unwrap_or_else(|e| panic!("{e}"));
    }
}

/// `DepthToPointsParams` with its first padding word forgotten: every later
/// field moves by 4 bytes.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct DriftedParams {
    width: u32,
    height: u32,
    crop_enabled: u32,
    depth_scale: f32,
    z_min: f32,
    z_max: f32,
    _pad1: f32,
    bed_row0: [f32; 4],
    bed_row1: [f32; 4],
    bed_row2: [f32; 4],
    crop_min: [f32; 4],
    crop_max: [f32; 4],
}

#[test]
fn a_drifted_struct_is_caught() {
    macro_rules! f {
        ($($n:ident),*) => { vec![$(FieldLayout { name: stringify!($n), offset: std::mem::offset_of!(DriftedParams, $n), size: layout::field_size(|s: &DriftedParams| &s.$n) }),*] };
    }
    let drifted = StructLayout {
        name: "DepthToPointsParams",
        shader: "depth_to_points",
        size: std::mem::size_of::<DriftedParams>(),
        fields: f!(
            width,
            height,
            crop_enabled,
            depth_scale,
            z_min,
            z_max,
            _pad1,
            bed_row0,
            bed_row1,
            bed_row2,
            crop_min,
            crop_max
        ),
    };
    let e = check(&drifted).expect_err("a missing padding word must be caught");
    assert!(e.contains("depth_scale @ 12") && e.contains("field count"), "{e}");

    // Same fields, one swapped in order: caught by name and offset.
    let mut swapped = layout::DepthToPointsParams::layout();
    swapped.fields.swap(4, 5);
    assert!(check(&swapped).is_err());
}

/// The GPU frame's counters and readback header are covered: each is in
/// `layout::all`, and a field drifted by one word is caught.
#[test]
fn the_frame_counters_and_readback_header_are_checked() {
    let names: Vec<&str> = layout::all().iter().map(|s| s.name).collect();
    for n in ["ClusterInfo", "CompactTotal", "FrameReadback", "PlaneState"] {
        assert!(names.contains(&n), "{n} is not in layout::all()");
    }
    for (mut s, field) in [
        (layout::ClusterInfo::layout(), "origin"),
        (layout::FrameReadback::layout(), "info"),
    ] {
        check(&s).unwrap_or_else(|e| panic!("{e}"));
        let f = s.fields.iter_mut().find(|f| f.name == field).unwrap();
        f.offset += 4;
        let e = check(&s).expect_err("a field one word off must be caught");
        assert!(e.contains(field), "{e}");
    }
}
