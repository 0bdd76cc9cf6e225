//! The clustering oracle: the thesis' algorithm on a kd-tree, with the
//! neighbour test every implementation shares ([`super::close`]).

use glam::Vec4;

use super::{close, sort_clusters};

/// The thesis' algorithm (section 3.6, steps 1-6) on a kd-tree:
///
/// 1. build a kd-tree of the points;
/// 2. start with an empty list of clusters and a queue;
/// 3. for every point not yet processed, add it to the queue;
/// 4. for every point in the queue, find its neighbours closer than κr and
///    add the unprocessed ones to the queue;
/// 5. when the queue is empty, it is a cluster;
/// 6. repeat until every point is processed.
pub fn cluster_kdtree(points: &[Vec4], tolerance: f32, min: usize, max: usize) -> Vec<Vec<u32>> {
    use kiddo::float::kdtree::KdTree;
    use kiddo::SquaredEuclidean;
    let r2 = tolerance * tolerance;
    let mut tree: KdTree<f32, u64, 3, 256, u32> = KdTree::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        tree.add(&[p.x, p.y, p.z], i as u64);
    }
    let mut processed = vec![false; points.len()];
    let mut clusters = Vec::new();
    for s in 0..points.len() {
        if processed[s] {
            continue;
        }
        processed[s] = true;
        let mut queue = vec![s as u32];
        let mut k = 0;
        while k < queue.len() {
            let q = points[queue[k] as usize];
            // Query a hair wide, then apply the exact shared test.
            for nb in tree.within_unsorted::<SquaredEuclidean>(&[q.x, q.y, q.z], r2 * 1.0001 + 1e-12) {
                let j = nb.item as usize;
                if !processed[j] && close(q, points[j], r2) {
                    processed[j] = true;
                    queue.push(j as u32);
                }
            }
            k += 1;
        }
        if queue.len() >= min && queue.len() <= max {
            clusters.push(queue);
        }
    }
    sort_clusters(clusters)
}
