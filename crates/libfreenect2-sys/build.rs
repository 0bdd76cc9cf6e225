//! Finds libfreenect2 through pkg-config (`freenect2.pc`; `scripts/install-libfreenect2`
//! prints the PKG_CONFIG_PATH) and compiles the C shim against it.

fn main() {
    println!("cargo:rerun-if-changed=shim/shim.cpp");
    println!("cargo:rerun-if-env-changed=PKG_CONFIG_PATH");
    let lib = match pkg_config::Config::new().atleast_version("0.2").probe("freenect2") {
        Ok(l) => l,
        Err(e) => panic!(
            "libfreenect2 not found through pkg-config ({e}): run scripts/install-libfreenect2 and export the PKG_CONFIG_PATH it prints"
        ),
    };
    let mut b = cc::Build::new();
    b.cpp(true).file("shim/shim.cpp").flag_if_supported("-std=c++11");
    for p in &lib.include_paths {
        b.include(p);
    }
    b.compile("freenect2_shim");
    // For the crates that link it (`DEP_FREENECT2_LIBDIR` in their build
    // scripts): where the library is, so they can find it at run time.
    if let Some(dir) = lib.link_paths.first() {
        println!("cargo:libdir={}", dir.display());
    }
}
