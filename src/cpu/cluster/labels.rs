//! From a labelling to clusters: each label's points, kept by size and put
//! in the order every implementation returns (largest first).

use std::collections::HashMap;

/// Clusters as sorted index lists, largest first (ties: smallest first index).
pub fn sort_clusters(mut c: Vec<Vec<u32>>) -> Vec<Vec<u32>> {
    for v in &mut c {
        v.sort_unstable();
    }
    c.sort_by(|a, b| b.len().cmp(&a.len()).then(a[0].cmp(&b[0])));
    c
}

/// Clusters from labels, filtered by size, largest first. Labels are point
/// indices (each cluster's root) in an array as long as the points; any
/// other label is grouped through a map.
pub fn clusters_from_labels(labels: &[u32], min: usize, max: usize) -> Vec<Vec<u32>> {
    let n = labels.len();
    if labels.iter().any(|&l| l as usize >= n) {
        let mut by_root: HashMap<u32, Vec<u32>> = HashMap::new();
        for (i, &l) in labels.iter().enumerate() {
            by_root.entry(l).or_default().push(i as u32);
        }
        let keep = by_root.into_values().filter(|c| c.len() >= min && c.len() <= max);
        return sort_clusters(keep.collect());
    }
    let mut size = vec![0u32; n];
    for &l in labels {
        size[l as usize] += 1;
    }
    let mut slot = vec![u32::MAX; n];
    let mut clusters: Vec<Vec<u32>> = Vec::new();
    for (i, &l) in labels.iter().enumerate() {
        let l = l as usize;
        if slot[l] == u32::MAX && (min..=max).contains(&(size[l] as usize)) {
            slot[l] = clusters.len() as u32;
            clusters.push(Vec::with_capacity(size[l] as usize));
        }
        if slot[l] != u32::MAX {
            clusters[slot[l] as usize].push(i as u32);
        }
    }
    sort_clusters(clusters)
}
