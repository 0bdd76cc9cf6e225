//! The CPU frame pipeline allocates nothing per frame in the steady state:
//! a counting global allocator sees zero allocations (on any thread, rayon's
//! workers included) over 200 frames of simulated 512x424 `field-nz` with the
//! simulated detector's boxes, after the first frames have run.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);
static COUNTING: AtomicBool = AtomicBool::new(false);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn frame_pipeline_allocates_nothing_per_frame() {
    use asparagus_vision::mask::BoxMask;
    use asparagus_vision::perceive::cpu::FramePipeline;
    // This thread joins the rayon pool as its worker 0 (as `main` makes the
    // binary's thread): a parallel section it starts is then a local job, not
    // one injected from outside (rayon's injector allocates a block of 63
    // slots as it goes).
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get()).max(2);
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .use_current_thread()
        .build_global()
        .unwrap();
    let (calib, frames, boxes) = asparagus_vision::bench::pipeline_frames(512, 424, 8).unwrap();
    let (boxes, rgb_of) = boxes.unwrap();
    // The engine's configuration (`run`, `eval harvest`).
    let cfg = asparagus_vision::config::Config::default().perceive().for_field();
    let mut pipe = FramePipeline::new(&calib, &Default::default(), cfg).unwrap();
    let mut spears = 0;
    let run = |pipe: &mut FramePipeline, i: usize| {
        let mask = BoxMask::Boxes {
            boxes: &boxes[i % frames.len()],
            rgb_of: &rgb_of,
            margin: 4.0,
            shift: [0.0; 3],
        };
        pipe.run(&frames[i % frames.len()], &mask).unwrap().spears.len()
    };
    // Warm-up: rayon starts its threads, buffers reach their sizes.
    for i in 0..2 {
        run(&mut pipe, i);
    }
    COUNTING.store(true, Ordering::SeqCst);
    for i in 0..200 {
        spears += run(&mut pipe, i);
    }
    COUNTING.store(false, Ordering::SeqCst);
    let n = ALLOCS.load(Ordering::SeqCst);
    assert!(
        spears > 0,
        "no spears found: the frames did not exercise the whole pipeline"
    );
    assert_eq!(n, 0, "{n} allocations in 200 steady-state frames");
}
