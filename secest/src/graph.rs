//! The baseline communication graph and the generators a researcher expects.
//!
//! Nodes are `0..n`. An edge `(from, to)` means `from` can send to `to`; `N_i` is the set of
//! in-neighbours of `i`. Self-loops and repeated edges are rejected. All lists are sorted,
//! so every iteration over the graph has one fixed order.

use crate::rng::{below, unit, CounterRng, Purpose};
use thiserror::Error;

#[derive(Debug, Error, Clone, PartialEq)]
pub enum GraphError {
    #[error("the graph has no nodes")]
    Empty,
    #[error("edge {index} ({from} -> {to}) names node {bad}, but the graph has nodes 0..{n}")]
    NodeOutOfRange {
        index: usize,
        from: usize,
        to: usize,
        bad: usize,
        n: usize,
    },
    #[error("edge {index} ({node} -> {node}) is a self-loop")]
    SelfLoop { index: usize, node: usize },
    #[error("edge {index} ({from} -> {to}) is listed twice")]
    Duplicate {
        index: usize,
        from: usize,
        to: usize,
    },
    #[error("{0}")]
    Parameter(String),
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Graph {
    in_nbrs: Vec<Vec<usize>>,
    out_nbrs: Vec<Vec<usize>>,
}

impl Graph {
    /// A graph from directed edges `(from, to)`.
    pub fn from_edges(n: usize, edges: &[(usize, usize)]) -> Result<Self, GraphError> {
        if n == 0 {
            return Err(GraphError::Empty);
        }
        let mut in_nbrs = vec![Vec::new(); n];
        for (index, &(from, to)) in edges.iter().enumerate() {
            for bad in [from, to] {
                if bad >= n {
                    return Err(GraphError::NodeOutOfRange {
                        index,
                        from,
                        to,
                        bad,
                        n,
                    });
                }
            }
            if from == to {
                return Err(GraphError::SelfLoop { index, node: from });
            }
            in_nbrs[to].push(from);
        }
        for (to, list) in in_nbrs.iter_mut().enumerate() {
            list.sort_unstable();
            if let Some(w) = list.windows(2).find(|w| w[0] == w[1]) {
                let from = w[0];
                let index = edges
                    .iter()
                    .enumerate()
                    .filter(|(_, &e)| e == (from, to))
                    .nth(1)
                    .map_or(0, |(i, _)| i);
                return Err(GraphError::Duplicate { index, from, to });
            }
        }
        Ok(Self::from_in_lists(in_nbrs))
    }

    /// Undirected edges: each pair becomes two directed edges.
    pub fn from_undirected(n: usize, edges: &[(usize, usize)]) -> Result<Self, GraphError> {
        let both: Vec<(usize, usize)> = edges.iter().flat_map(|&(a, b)| [(a, b), (b, a)]).collect();
        Self::from_edges(n, &both)
    }

    fn from_in_lists(mut in_nbrs: Vec<Vec<usize>>) -> Self {
        let n = in_nbrs.len();
        let mut out_nbrs = vec![Vec::new(); n];
        for (to, list) in in_nbrs.iter_mut().enumerate() {
            list.sort_unstable();
            list.dedup();
            for &from in list.iter() {
                out_nbrs[from].push(to);
            }
        }
        Self { in_nbrs, out_nbrs }
    }

    /// Every node hears every other node.
    pub fn complete(n: usize) -> Result<Self, GraphError> {
        if n == 0 {
            return Err(GraphError::Empty);
        }
        Ok(Self::from_in_lists(
            (0..n)
                .map(|i| (0..n).filter(|&j| j != i).collect())
                .collect(),
        ))
    }

    /// Node `i` hears `i-1, ..., i-k` and `i+1, ..., i+k` (mod `n`): in-degree `2k`.
    /// `k = 1` is the ring.
    pub fn circulant(n: usize, k: usize) -> Result<Self, GraphError> {
        if n == 0 {
            return Err(GraphError::Empty);
        }
        if k == 0 || k > (n - 1) / 2 {
            return Err(GraphError::Parameter(format!(
                "circulant needs 1 <= k < n/2 (got k = {k}, n = {n}); use `complete` for k >= n/2"
            )));
        }
        Ok(Self::from_in_lists(
            (0..n)
                .map(|i| {
                    (1..=k)
                        .flat_map(|d| [(i + n - d) % n, (i + d) % n])
                        .collect()
                })
                .collect(),
        ))
    }

    /// A random graph that is strongly `r`-robust with respect to every source set that
    /// contains the `roots` first nodes (`roots >= r`): the roots form a clique and every
    /// later node `i` hears `r` distinct nodes drawn uniformly from `0..i`. On top of that,
    /// every other ordered pair becomes an edge with probability `extra_p`, and with
    /// `undirected` every edge is mirrored. Adding edges never breaks strong robustness.
    pub fn random_robust(
        n: usize,
        r: usize,
        roots: usize,
        extra_p: f64,
        undirected: bool,
        seed: u64,
    ) -> Result<Self, GraphError> {
        if n == 0 {
            return Err(GraphError::Empty);
        }
        if r == 0 || roots < r || roots > n {
            return Err(GraphError::Parameter(format!(
                "random-robust needs 1 <= r <= roots <= nodes (got r = {r}, roots = {roots}, nodes = {n})"
            )));
        }
        if !(0.0..=1.0).contains(&extra_p) {
            return Err(GraphError::Parameter(format!(
                "random-robust needs 0 <= extra_p <= 1 (got {extra_p})"
            )));
        }
        // In-neighbour lists (sorted and deduplicated by `from_in_lists`): O(n r) memory,
        // where an `n x n` matrix took 100 MB at 10,000 nodes and 10 GB at 100,000.
        let mut in_lists: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (to, list) in in_lists.iter_mut().enumerate().take(roots) {
            list.extend((0..roots).filter(|&from| from != to));
        }
        let mut pick = CounterRng::new(seed, Purpose::Graph, 0);
        let mut idx = 0u64;
        let mut draw = |bound: u64| {
            let w = pick.at(idx);
            idx += 1;
            below(w, bound)
        };
        // A partial Fisher-Yates over `0..to` whose pool is the identity but for the
        // positions the swaps moved (at most 2 r of them), kept aside: the same picks as a
        // pool of `to` entries, in O(r) per node instead of O(to).
        let mut moved: Vec<(usize, usize)> = Vec::with_capacity(2 * r);
        let at = |moved: &[(usize, usize)], i: usize| {
            moved.iter().find(|&&(p, _)| p == i).map_or(i, |&(_, v)| v)
        };
        let set = |moved: &mut Vec<(usize, usize)>, i: usize, v: usize| match moved
            .iter_mut()
            .find(|(p, _)| *p == i)
        {
            Some(e) => e.1 = v,
            None => moved.push((i, v)),
        };
        for (to, list) in in_lists.iter_mut().enumerate().skip(roots) {
            moved.clear();
            for s in 0..r {
                let j = s + draw((to - s) as u64) as usize;
                let (ps, pj) = (at(&moved, s), at(&moved, j));
                set(&mut moved, s, pj);
                set(&mut moved, j, ps);
                list.push(pj);
            }
        }
        if extra_p > 0.0 {
            let mut extra = CounterRng::new(seed, Purpose::Graph, 1);
            for (to, list) in in_lists.iter_mut().enumerate() {
                for from in 0..n {
                    if from != to && unit(extra.at((to * n + from) as u64)) < extra_p {
                        list.push(from);
                    }
                }
            }
        }
        if undirected {
            let edges: Vec<(usize, usize)> = in_lists
                .iter()
                .enumerate()
                .flat_map(|(to, list)| list.iter().map(move |&from| (to, from)))
                .collect();
            for (to, from) in edges {
                in_lists[from].push(to);
            }
        }
        Ok(Self::from_in_lists(in_lists))
    }

    /// Erdős–Rényi: every ordered pair (every unordered pair with `undirected`) is an edge
    /// with probability `p`. No robustness is promised: ask `check`.
    pub fn erdos_renyi(n: usize, p: f64, undirected: bool, seed: u64) -> Result<Self, GraphError> {
        if n == 0 {
            return Err(GraphError::Empty);
        }
        if !(0.0..=1.0).contains(&p) {
            return Err(GraphError::Parameter(format!(
                "erdos-renyi needs 0 <= p <= 1 (got {p})"
            )));
        }
        let mut rng = CounterRng::new(seed, Purpose::Graph, 2);
        let mut in_nbrs = vec![Vec::new(); n];
        for to in 0..n {
            for from in 0..n {
                if from == to || (undirected && from > to) {
                    continue;
                }
                if unit(rng.at((to * n + from) as u64)) < p {
                    in_nbrs[to].push(from);
                    if undirected {
                        in_nbrs[from].push(to);
                    }
                }
            }
        }
        Ok(Self::from_in_lists(in_nbrs))
    }

    pub fn len(&self) -> usize {
        self.in_nbrs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.in_nbrs.is_empty()
    }
    /// `N_i`, sorted.
    pub fn in_neighbours(&self, i: usize) -> &[usize] {
        &self.in_nbrs[i]
    }
    /// Out-neighbours of `i`, sorted.
    pub fn out_neighbours(&self, i: usize) -> &[usize] {
        &self.out_nbrs[i]
    }
    pub fn edge_count(&self) -> usize {
        self.in_nbrs.iter().map(Vec::len).sum()
    }
    /// Every edge `(from, to)`, ordered by `to`, then `from`.
    pub fn edges(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.in_nbrs
            .iter()
            .enumerate()
            .flat_map(|(to, list)| list.iter().map(move |&from| (from, to)))
    }
    pub fn has_edge(&self, from: usize, to: usize) -> bool {
        self.in_nbrs[to].binary_search(&from).is_ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `random_robust` as it was (an `n x n` matrix and a pool of `to` entries per node,
    /// a611403), with its parameter checks left out: the oracle of the test below.
    fn random_robust_as_it_was(
        n: usize,
        r: usize,
        roots: usize,
        extra_p: f64,
        undirected: bool,
        seed: u64,
    ) -> Result<Graph, GraphError> {
        let mut adj = vec![vec![false; n]; n]; // adj[to][from]
        for to in 0..roots {
            for from in 0..roots {
                adj[to][from] = from != to;
            }
        }
        let mut pick = CounterRng::new(seed, Purpose::Graph, 0);
        let mut idx = 0u64;
        let mut draw = |bound: u64| {
            let w = pick.at(idx);
            idx += 1;
            below(w, bound)
        };
        for to in roots..n {
            // Partial Fisher-Yates over 0..to.
            let mut pool: Vec<usize> = (0..to).collect();
            for s in 0..r {
                let j = s + draw((to - s) as u64) as usize;
                pool.swap(s, j);
                adj[to][pool[s]] = true;
            }
        }
        if extra_p > 0.0 {
            let mut extra = CounterRng::new(seed, Purpose::Graph, 1);
            for to in 0..n {
                for from in 0..n {
                    if from != to && unit(extra.at((to * n + from) as u64)) < extra_p {
                        adj[to][from] = true;
                    }
                }
            }
        }
        if undirected {
            for to in 0..n {
                for from in 0..n {
                    if adj[to][from] {
                        adj[from][to] = true;
                    }
                }
            }
        }
        Ok(Graph::from_in_lists(
            adj.iter()
                .map(|row| (0..n).filter(|&f| row[f]).collect())
                .collect(),
        ))
    }

    /// The sparse `random_robust` draws the same graphs as the matrix it replaced: every
    /// size from the roots alone up, with and without extra edges and symmetrisation.
    #[test]
    fn random_robust_draws_the_graphs_it_drew() {
        for (n, r, roots) in [
            (1, 1, 1),
            (5, 2, 2),
            (9, 3, 4),
            (40, 5, 6),
            (120, 7, 7),
            (300, 20, 24),
        ] {
            for extra_p in [0.0, 0.05] {
                for undirected in [false, true] {
                    for seed in [0, 1, 0xdead_beef] {
                        let got = Graph::random_robust(n, r, roots, extra_p, undirected, seed)
                            .expect("graph");
                        let want = random_robust_as_it_was(n, r, roots, extra_p, undirected, seed)
                            .expect("graph");
                        assert_eq!(
                            got.in_nbrs, want.in_nbrs,
                            "{n} {r} {roots} {extra_p} {undirected} {seed}"
                        );
                        assert_eq!(got.out_nbrs, want.out_nbrs);
                    }
                }
            }
        }
    }

    #[test]
    fn edge_list_validation() {
        assert!(matches!(
            Graph::from_edges(2, &[(0, 2)]),
            Err(GraphError::NodeOutOfRange { bad: 2, .. })
        ));
        assert!(matches!(
            Graph::from_edges(2, &[(1, 1)]),
            Err(GraphError::SelfLoop { node: 1, .. })
        ));
        assert!(matches!(
            Graph::from_edges(3, &[(0, 1), (2, 1), (0, 1)]),
            Err(GraphError::Duplicate {
                index: 2,
                from: 0,
                to: 1
            })
        ));
        let g = Graph::from_edges(3, &[(2, 0), (1, 0), (0, 1)]).unwrap();
        assert_eq!(g.in_neighbours(0), &[1, 2]);
        assert_eq!(g.out_neighbours(0), &[1]);
        assert_eq!(g.edges().collect::<Vec<_>>(), vec![(1, 0), (2, 0), (0, 1)]);
    }

    #[test]
    fn generators_have_the_promised_degrees() {
        let c = Graph::complete(5).unwrap();
        assert!((0..5).all(|i| c.in_neighbours(i).len() == 4));
        let r = Graph::circulant(7, 2).unwrap();
        assert!((0..7).all(|i| r.in_neighbours(i).len() == 4));
        assert_eq!(r.in_neighbours(0), &[1, 2, 5, 6]);
        assert!(Graph::circulant(4, 2).is_err());
        let g = Graph::random_robust(30, 3, 4, 0.0, false, 9).unwrap();
        for i in 4..30 {
            assert_eq!(g.in_neighbours(i).len(), 3);
            assert!(g.in_neighbours(i).iter().all(|&l| l < i));
        }
        assert_eq!(g, Graph::random_robust(30, 3, 4, 0.0, false, 9).unwrap());
        assert_ne!(g, Graph::random_robust(30, 3, 4, 0.0, false, 10).unwrap());
        let u = Graph::erdos_renyi(20, 0.3, true, 1).unwrap();
        for (from, to) in u.edges() {
            assert!(u.has_edge(to, from));
        }
    }
}
