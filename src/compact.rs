//! Order-preserving compaction on the thread pool: the kept items of each
//! chunk are counted first, then the chunks are copied in parallel, each
//! into its own range of the output (halves split recursively, so nothing
//! is allocated).

use rayon::prelude::*;

/// Items per chunk: one task counts or copies a chunk.
pub const CHUNK: usize = 32_768;

/// Where kept items go: `put(k, i)` stores item `i` at output position `k`
/// (counted from this sink's start); `split_at(k)` cuts the sink in two;
/// `put_kept` stores the kept items of a range in order from position 0
/// (a sink may do it without a branch per item).
pub trait Sink: Send + Sized {
    fn split_at(self, k: usize) -> (Self, Self);
    fn put(&mut self, k: usize, i: usize);
    fn put_kept(&mut self, start: usize, end: usize, keep: &impl Fn(usize) -> bool) {
        for (k, i) in (start..end).filter(|&i| keep(i)).enumerate() {
            self.put(k, i);
        }
    }
}

/// Count the kept items of `0..n` per chunk into `counts`; return the total.
pub fn count(n: usize, keep: &(impl Fn(usize) -> bool + Sync), counts: &mut Vec<usize>) -> usize {
    (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| (c * CHUNK..((c + 1) * CHUNK).min(n)).filter(|&i| keep(i)).count())
        .collect_into_vec(counts);
    counts.iter().sum()
}

/// Put the kept items of `0..n` into `out` in order, after [`count`] gave
/// `counts`; `out` holds exactly their total.
pub fn copy(n: usize, counts: &[usize], keep: &(impl Fn(usize) -> bool + Sync), out: impl Sink) {
    copy_from(0, n, counts, keep, out);
}

fn copy_from(start: usize, end: usize, counts: &[usize], keep: &(impl Fn(usize) -> bool + Sync), out: impl Sink) {
    if counts.len() > 1 {
        let h = counts.len() / 2;
        let mid = (start + h * CHUNK).min(end);
        let (o0, o1) = out.split_at(counts[..h].iter().sum());
        rayon::join(
            || copy_from(start, mid, &counts[..h], keep, o0),
            || copy_from(mid, end, &counts[h..], keep, o1),
        );
        return;
    }
    let mut out = out;
    out.put_kept(start, end, keep);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plain slice sink filled by a function of the item's index.
    struct SliceSink<'a, T, F> {
        out: &'a mut [T],
        item: &'a F,
    }

    impl<'a, T: Send, F: Fn(usize) -> T + Sync> Sink for SliceSink<'a, T, F> {
        fn split_at(self, k: usize) -> (Self, Self) {
            let (a, b) = self.out.split_at_mut(k);
            (
                SliceSink {
                    out: a,
                    item: self.item,
                },
                SliceSink {
                    out: b,
                    item: self.item,
                },
            )
        }
        fn put(&mut self, k: usize, i: usize) {
            self.out[k] = (self.item)(i);
        }
    }

    /// The kept items in order, whatever the length against the chunks,
    /// and exactly as many as counted.
    #[test]
    fn keeps_order_across_chunks() {
        let mut counts = Vec::new();
        for n in [0, 1, CHUNK - 1, CHUNK, CHUNK + 1, 4 * CHUNK + 5] {
            let keep = |i: usize| i % 3 != 1 && i % 11 != 0;
            let total = count(n, &keep, &mut counts);
            let want: Vec<u64> = (0..n).filter(|&i| keep(i)).map(|i| i as u64 * 7).collect();
            assert_eq!(total, want.len(), "n {n}");
            let mut out = vec![0u64; total];
            let item = |i: usize| i as u64 * 7;
            copy(
                n,
                &counts,
                &keep,
                SliceSink {
                    out: &mut out,
                    item: &item,
                },
            );
            assert_eq!(out, want, "n {n}");
        }
    }
}
