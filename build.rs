//! With the `kinect2` feature: the engine's binaries and tests find
//! libfreenect2 at run time where it was found at build time (an rpath to
//! the prefix `scripts/install-libfreenect2` installed into), without
//! LD_LIBRARY_PATH. Without the feature this does nothing.

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_FREENECT2_LIBDIR");
    if let Ok(dir) = std::env::var("DEP_FREENECT2_LIBDIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
