//! Property tests of every parser of external data: arbitrary bytes, and
//! mutations of valid files (bytes flipped, cut short, spliced in), give `Ok`
//! or an `Err`, never a panic, and never allocate more than a stated bound
//! (a per-thread counting allocator measures each case's peak). The case
//! budget is fixed (`CASES` per property; `PROPTEST_CASES` overrides it).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::{Read, Write};
use std::path::Path;

use asparagus_vision::io::{depth_image, galil, pcd, qsb};
use asparagus_vision::track::motion::{MotionController, RailsConfig};
use asparagus_vision::{CameraCalibration, Config, DepthFrame};
use proptest::prelude::*;

/// Cases per property: enough to find the shallow panics, small enough for CI.
const CASES: u32 = 256;

thread_local! {
    static LIVE: Cell<usize> = const { Cell::new(0) };
    static PEAK: Cell<usize> = const { Cell::new(0) };
}

/// The system allocator, counting this thread's live bytes and their peak.
struct Counting;

fn note(grow: usize, shrink: usize) {
    let _ = LIVE.try_with(|l| {
        let v = (l.get() + grow).saturating_sub(shrink);
        l.set(v);
        let _ = PEAK.try_with(|p| p.set(p.get().max(v)));
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        note(l.size(), 0);
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        note(l.size(), 0);
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        note(0, l.size());
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        note(new, l.size());
        unsafe { System.realloc(p, l, new) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// `f`'s result and the most bytes it had allocated at once beyond what was live before.
fn peak<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.with(|l| l.get());
    PEAK.with(|p| p.set(base));
    let r = f();
    (r, PEAK.with(|p| p.get()) - base)
}

/// A byte string edited: `flips` (position, xor) applied, then cut at `cut`
/// (a fraction of its length, 1 keeps it whole), then `splice` inserted at `at`.
fn mutate(base: &[u8], flips: &[(usize, u8)], cut: f64, at: usize, splice: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    for &(i, x) in flips {
        if !b.is_empty() {
            let k = i % b.len();
            b[k] ^= x;
        }
    }
    b.truncate((b.len() as f64 * cut.clamp(0.0, 1.0)).round() as usize);
    let at = if b.is_empty() { 0 } else { at % b.len() };
    b.splice(at..at, splice.iter().copied());
    b
}

fn mutation() -> impl Strategy<Value = (Vec<(usize, u8)>, f64, usize, Vec<u8>)> {
    (
        prop::collection::vec((any::<usize>(), 1u8..=255), 0..8),
        prop_oneof![Just(1.0), 0.0..1.0f64],
        any::<usize>(),
        prop::collection::vec(any::<u8>(), 0..16),
    )
}

/// Small valid PCDs of all three encodings (binary_compressed: the vendored
/// milk carton scan).
fn pcds() -> Vec<Vec<u8>> {
    let ascii = b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n1 2 3 0\n4 5 6 1\nnan 0 0 2\n".to_vec();
    let mut binary =
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 2\nPOINTS 4\nDATA binary\n"
            .to_vec();
    for v in 0..12 {
        binary.extend((v as f32 * 0.25).to_le_bytes());
    }
    let compressed = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("data/pcl_tutorial_scans/milk_cartoon_all_small_clorox.pcd"),
    )
    .unwrap();
    vec![ascii, binary, compressed]
}

/// A small depth image as PNG and as TIFF bytes.
fn depth_images() -> Vec<Vec<u8>> {
    let dir = tempfile::tempdir().unwrap();
    let f = DepthFrame::new(16, 12, (0..192).map(|i| (i * 37 % 5000) as u16).collect()).unwrap();
    let png = dir.path().join("d.png");
    depth_image::write_png16(&png, &f).unwrap();
    let tiff = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("data/depth_frames/pcl_openni_2012/frame_20121214T142256.332395_depth.tiff"),
    )
    .unwrap();
    vec![std::fs::read(png).unwrap(), tiff]
}

/// A controller's side of a byte stream: `replies` to read, writes kept.
struct Fake(std::io::Cursor<Vec<u8>>);
impl Read for Fake {
    fn read(&mut self, b: &mut [u8]) -> std::io::Result<usize> {
        self.0.read(b)
    }
}
impl Write for Fake {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(CASES))]

    #[test]
    fn pcd_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..512), head in 0usize..3) {
        // Arbitrary bytes, and arbitrary bytes after a plausible header's start.
        let mut b = [&b"VERSION 0.7\nFIELDS x y z\n"[..], b"", b"# .PCD\n"][head].to_vec();
        b.extend(bytes);
        let (_, used) = peak(|| pcd::parse_pcd(Path::new("fuzz.pcd"), &b));
        prop_assert!(used <= 256 * b.len() + (1 << 20), "{used} bytes for {} input bytes", b.len());
    }

    #[test]
    fn mutated_pcds_never_panic(k in 0usize..3, (flips, cut, at, splice) in mutation()) {
        let b = mutate(&pcds()[k], &flips, cut, at, &splice);
        let (_, used) = peak(|| pcd::parse_pcd(Path::new("mutant.pcd"), &b));
        prop_assert!(used <= 256 * b.len() + (1 << 20), "{used} bytes for {} input bytes", b.len());
    }

    #[test]
    fn mutated_depth_images_never_panic(k in 0usize..2, (flips, cut, at, splice) in mutation()) {
        let b = mutate(&depth_images()[k], &flips, cut, at, &splice);
        let calib = CameraCalibration::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/openni_525.toml")).unwrap();
        let (_, used) = peak(|| depth_image::decode_depth_image(Path::new("mutant"), &b, Some(&calib)));
        // At most the decoder's buffers for the calibration's 640 x 480 pixels.
        prop_assert!(used <= 16 * 640 * 480 + 8 * b.len() + (1 << 20), "{used} bytes");
    }

    #[test]
    fn config_text_never_panics(text in "[\\[\\]a-z_.=0-9 \"\\-\n]{0,200}", (flips, cut, at, splice) in mutation()) {
        let _ = Config::parse(&text);
        let defaults = Config::default().to_documented_toml().unwrap();
        let m = mutate(defaults.as_bytes(), &flips, cut, at, &splice);
        let (_, used) = peak(|| Config::parse(&String::from_utf8_lossy(&m)));
        prop_assert!(used <= 64 * m.len() + (1 << 20), "{used} bytes");
    }

    #[test]
    fn calibration_text_never_panics((flips, cut, at, splice) in mutation()) {
        let good = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration/kinect_v2.toml")).unwrap();
        let m = mutate(&good, &flips, cut, at, &splice);
        let (_, used) = peak(|| CameraCalibration::parse(&String::from_utf8_lossy(&m)));
        prop_assert!(used <= 64 * m.len() + (1 << 20), "{used} bytes");
    }

    #[test]
    fn galil_replies_never_panic_or_hang(replies in prop::collection::vec(prop_oneof![Just(b':'), Just(b'?'), Just(b'\r'), Just(b'\n'), any::<u8>()], 0..256)) {
        let (_, used) = peak(|| {
            if let Ok(mut c) = galil::GalilClient::over(Fake(std::io::Cursor::new(replies.clone())), "fuzz", RailsConfig::default()) {
                let _ = c.position();
                let _ = c.in_motion();
                let _ = c.move_to([0.1, 0.0, 0.0]);
                let _ = c.stop();
            }
        });
        prop_assert!(used <= 64 * 1024, "{used} bytes");
    }

    #[test]
    fn mutated_ros_messages_never_panic(k in 0usize..4, (flips, cut, at, splice) in mutation()) {
        use asparagus_vision::io::ros::msgs;
        let b = mutate(&ros_messages()[k], &flips, cut, at, &splice);
        let (_, used) = peak(|| {
            let _ = msgs::Image::decode(&b);
            let _ = msgs::decode_camera_info(&b, 0.001);
            let _ = msgs::decode_box_array(&b);
            let _ = msgs::decode_encoder_count(&b);
            let _ = msgs::decode_odometry(&b);
            let _ = msgs::CompressedImage::decode(&b);
            let _ = msgs::decode_string(&b);
        });
        prop_assert!(used <= 4 * b.len() + 4096, "{used} bytes for {} input bytes", b.len());
    }

    #[test]
    fn mutated_bags_never_panic(k in 0usize..2, (flips, cut, at, splice) in mutation()) {
        use asparagus_vision::io::source::FrameSource;
        // A colour image is as large as its header says, up to the pixel
        // limit: a smaller limit here (the depth images' property is
        // bounded by its calibration, and no other property reads images).
        std::env::set_var("ASPARAGUS_MAX_PIXELS", "1048576");
        let name = ["depth16.mcap", "depth32.mcap"][k];
        let good = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/ros").join(name)).unwrap();
        let b = mutate(&good, &flips, cut, at, &splice);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mutant.mcap");
        std::fs::write(&path, &b).unwrap();
        let (_, used) = peak(|| {
            if let Ok(mut s) = asparagus_vision::io::mcap_source::McapSource::open(&path, &Default::default(), None) {
                for _ in 0..4 {
                    if let Ok(None) = s.next_frame() {
                        break;
                    }
                }
            }
        });
        // The reader's record limit (64 x the file + 1 MiB) and a frame's
        // images (a colour image of at most 2^20 pixels, decoded and converted).
        prop_assert!(used <= 80 * b.len() + (12 << 20), "{used} bytes for {} input bytes", b.len());
    }

    #[test]
    fn qsb_lines_never_panic(line in "[ -~]{0,40}", raw in prop::collection::vec(any::<u8>(), 0..40)) {
        let _ = qsb::parse_reply(&line);
        let (_, used) = peak(|| qsb::parse_reply(&String::from_utf8_lossy(&raw)));
        prop_assert!(used <= 4096, "{used} bytes");
    }
}

/// Valid messages of the types a bag source decodes, to mutate.
fn ros_messages() -> Vec<Vec<u8>> {
    use asparagus_vision::io::ros::msgs::{self, Header, Image};
    let h = Header::new(12.5, "camera");
    let data: Vec<u8> = (0..=255).collect();
    vec![
        Image {
            header: h.clone(),
            height: 8,
            width: 16,
            encoding: "16UC1".into(),
            big_endian: false,
            step: 32,
            data: &data,
        }
        .encode(),
        msgs::camera_info(&h, &asparagus_vision::sim::kinect_v2()),
        msgs::box_array(&h, &[glam::Vec4::new(1.0, 2.0, 30.0, 40.0)], [0.0, 0.01, 0.0]),
        msgs::encoder_count(&h, 12345, 1 << 24, 1e-4),
    ]
}

/// The bound above means something: the counter sees an allocation.
#[test]
fn the_allocation_counter_counts() {
    let (v, used) = peak(|| vec![7u8; 1 << 20]);
    assert!(used >= 1 << 20 && v.len() == 1 << 20, "{used}");
    let ((), used) = peak(|| ());
    assert_eq!(used, 0);
}
