//! Every `.wgsl` in `shaders/` is listed in `gpu::shaders::SOURCES` and
//! validates with naga after its `#import`s are resolved.

use asparagus_vision::gpu::shaders;

/// Parse and validate one resolved shader; the error carries naga's report.
pub fn validate(name: &str) -> Result<naga::Module, String> {
    let src = shaders::source(name).map_err(|e| e.to_string())?;
    let module = naga::front::wgsl::parse_str(&src).map_err(|e| e.emit_to_string_with_path(&src, name))?;
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
        .validate(&module)
        .map_err(|e| e.emit_to_string_with_path(&src, name))?;
    Ok(module)
}

#[test]
fn every_shader_file_is_registered_and_validates() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension()? == "wgsl").then(|| p.file_stem().unwrap().to_string_lossy().into_owned())
        })
        .collect();
    on_disk.sort();
    let mut listed: Vec<String> = shaders::SOURCES.iter().map(|(n, _)| n.to_string()).collect();
    listed.sort();
    assert_eq!(on_disk, listed, "shaders/ and gpu::shaders::SOURCES disagree");
    for (name, text) in shaders::SOURCES {
        let disk = std::fs::read_to_string(dir.join(format!("{name}.wgsl"))).unwrap();
        assert_eq!(&disk, text, "{name}.wgsl");
        validate(name).unwrap_or_else(|e| panic!("shaders/{name}.wgsl does not validate:\n{e}"));
    }
}

#[test]
fn a_broken_shader_is_reported_not_accepted() {
    let src = "@compute @workgroup_size(1) fn main() { let x: u32 = 1.5; }";
    let m = naga::front::wgsl::parse_str(src);
    let bad = match m {
        Err(_) => true,
        Ok(m) => naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&m)
            .is_err(),
    };
    assert!(bad);
}

/// The value of `name`, a `u32` constant of shader file `file`.
fn u32_constant(file: &str, name: &str) -> u32 {
    let m = validate(file).unwrap();
    let (_, c) = m
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("{file}.wgsl defines {name}"));
    match &m.global_expressions[c.init] {
        naga::Expression::Literal(naga::Literal::U32(v)) => *v,
        other => panic!("{name} is {other:?}"),
    }
}

#[test]
fn workgroup_size_constant_matches_the_host() {
    assert_eq!(
        u32_constant("common", "WG_SIZE"),
        asparagus_vision::gpu::context::WG_SIZE
    );
}

#[test]
fn scored_points_per_invocation_match_the_host() {
    assert_eq!(
        u32_constant("ransac_common", "SCORE_PER"),
        asparagus_vision::cpu::ransac_score::SCORE_PER
    );
}

#[test]
fn a_gpu_validation_error_comes_back_as_an_error() {
    let ctx = crate::common::gpu();
    let r = ctx.scoped("deliberately bad shader", || {
        ctx.device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("bad"),
            source: wgpu::ShaderSource::Wgsl("fn main( {".into()),
        })
    });
    let e = r.expect_err("a bad shader must be an error").to_string();
    assert!(e.contains("deliberately bad shader"), "{e}");
}
