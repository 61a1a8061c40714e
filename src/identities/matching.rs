//! The one-to-one links of least total cost: which piece continues which. A greedy choice
//! (cheapest link first) can be far from it: taking A -> C blocks both A -> B and B -> C, the
//! pair that is right, and leaves C's own predecessor with nothing.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// The pairs (a, b) of `edges` (a, b, cost), at most one per a and one per b, that minimise
/// the sum of (cost - `reward`) over the pairs taken: a link is worth `reward` (what leaving an
/// end unlinked costs), so every link cheaper than it is taken where nothing better needs its
/// ends. Sorted by a. Exact: successive shortest augmenting paths (Dijkstra with potentials)
/// on the sparse graph, stopped when the cheapest path no longer lowers the total.
/// Deterministic: ties go to the lower index.
pub fn min_cost_links(n: usize, edges: &[(usize, usize, f64)], reward: f64) -> Vec<(usize, usize)> {
    // Nodes: 0 the source, 1..=n the ends (a), n+1..=2n the starts (b), 2n+1 the sink.
    let (source, sink) = (0, 2 * n + 1);
    let mut out_of: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for &(a, b, c) in edges {
        if c < reward {
            out_of[a].push((b, c - reward));
        }
    }
    for e in &mut out_of {
        e.sort_by(|x, y| x.0.cmp(&y.0));
    }
    let (mut next, mut prev): (Vec<Option<usize>>, Vec<Option<usize>>) = (vec![None; n], vec![None; n]);
    let cost = |out_of: &Vec<Vec<(usize, f64)>>, a: usize, b: usize| out_of[a].iter().find(|e| e.0 == b).unwrap().1;
    // Potentials keep every reduced cost >= 0; the costs are negative, so the starts begin at
    // their cheapest incoming link and the sink below all of them.
    let mut pot = vec![0.0f64; 2 * n + 2];
    for e in out_of.iter().flatten() {
        pot[n + 1 + e.0] = pot[n + 1 + e.0].min(e.1);
    }
    pot[sink] = pot[n + 1..=2 * n].iter().copied().fold(0.0, f64::min);
    let (mut dist, mut from) = (vec![f64::INFINITY; 2 * n + 2], vec![usize::MAX; 2 * n + 2]);
    loop {
        dist.fill(f64::INFINITY);
        from.fill(usize::MAX);
        dist[source] = 0.0;
        let mut heap = BinaryHeap::new();
        heap.push((Reverse(Ordered(0.0)), source));
        while let Some((Reverse(Ordered(d)), u)) = heap.pop() {
            if d > dist[u] {
                continue;
            }
            if u == sink {
                break;
            }
            let mut relax = |v: usize, c: f64, heap: &mut BinaryHeap<(Reverse<Ordered>, usize)>| {
                let nd = d + (c + pot[u] - pot[v]).max(0.0);
                if nd < dist[v] {
                    dist[v] = nd;
                    from[v] = u;
                    heap.push((Reverse(Ordered(nd)), v));
                }
            };
            if u == source {
                (0..n).filter(|&a| next[a].is_none()).for_each(|a| relax(1 + a, 0.0, &mut heap));
            } else if u <= n {
                let a = u - 1;
                for &(b, c) in &out_of[a] {
                    if next[a] != Some(b) {
                        relax(n + 1 + b, c, &mut heap);
                    }
                }
            } else {
                let b = u - n - 1;
                match prev[b] {
                    Some(a) => relax(1 + a, -cost(&out_of, a, b), &mut heap),
                    None => relax(sink, 0.0, &mut heap),
                }
            }
        }
        if !dist[sink].is_finite() || dist[sink] + pot[sink] - pot[source] >= -1e-12 {
            break;
        }
        let reach = dist[sink];
        for (p, d) in pot.iter_mut().zip(&dist) {
            *p += d.min(reach);
        }
        // Augment: the path alternates source -> a -> b (-> a' -> b' ...) -> sink.
        let mut v = from[sink];
        while v != source {
            let u = from[v];
            let (a, b) = (u - 1, v - n - 1);
            next[a] = Some(b);
            prev[b] = Some(a);
            v = from[u];
        }
    }
    (0..n).filter_map(|a| next[a].map(|b| (a, b))).collect()
}

/// An f64 ordered for the heap (the distances are never NaN), by `total_cmp` for every
/// comparison.
struct Ordered(f64);
impl PartialEq for Ordered {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other).is_eq()
    }
}
impl Eq for Ordered {}
impl PartialOrd for Ordered {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Ordered {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every one-to-one subset of the edges, for small cases: the least total.
    fn brute(edges: &[(usize, usize, f64)], reward: f64) -> f64 {
        fn go(k: usize, edges: &[(usize, usize, f64)], used_a: u32, used_b: u32, reward: f64) -> f64 {
            if k == edges.len() {
                return 0.0;
            }
            let skip = go(k + 1, edges, used_a, used_b, reward);
            let (a, b, c) = edges[k];
            if used_a & (1 << a) == 0 && used_b & (1 << b) == 0 && c < reward {
                skip.min(c - reward + go(k + 1, edges, used_a | 1 << a, used_b | 1 << b, reward))
            } else {
                skip
            }
        }
        go(0, edges, 0, 0, reward)
    }

    #[test]
    fn the_chain_greedy_misses() {
        // A(0) -> C(2) is the cheapest link, and greedy takes it, then E(4) -> D(3); A -> B(1)
        // and B -> C are one link more for less in all.
        let edges = [(0, 2, 6.5), (0, 1, 8.5), (1, 2, 7.3), (1, 3, 27.0), (0, 3, 26.0), (4, 3, 9.0)];
        let links = min_cost_links(5, &edges, 50.0);
        assert_eq!(links, vec![(0, 1), (1, 2), (4, 3)]);
    }

    #[test]
    fn equals_exhaustive_search() {
        // Counter-based pseudo-random instances (splitmix64), 8 ends and starts.
        let mut s = 0x9e3779b97f4a7c15u64;
        let mut rnd = move || {
            s = s.wrapping_add(0x9e3779b97f4a7c15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        for case in 0..300 {
            let n = 2 + case % 7;
            let mut edges = Vec::new();
            for a in 0..n {
                for b in 0..n {
                    if a != b && rnd() < 0.35 {
                        edges.push((a, b, 40.0 * rnd()));
                    }
                }
            }
            edges.truncate(16);
            let reward = 10.0 + 30.0 * rnd();
            let links = min_cost_links(n, &edges, reward);
            let mut used = (0u32, 0u32);
            let mut total = 0.0;
            for &(a, b) in &links {
                assert!(used.0 & (1 << a) == 0 && used.1 & (1 << b) == 0, "case {case}: not one to one");
                used = (used.0 | 1 << a, used.1 | 1 << b);
                total += edges.iter().find(|e| e.0 == a && e.1 == b).unwrap().2 - reward;
            }
            let best = brute(&edges, reward);
            assert!((total - best).abs() < 1e-9, "case {case}: {total} vs the best {best}");
        }
    }
}
