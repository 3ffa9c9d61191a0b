//! The design phase: MEDAGs, the strong-robustness verdict, and the f-local check.
//!
//! For a mode `j` with source set `S_j` and a threshold `r` (`2f+1` for SW-LFSE, `mf+1`
//! for the erasure algorithm), level 0 is `S_j`; in round `q = 1, 2, ...` every node not yet
//! placed that has at least `r` in-neighbours placed in earlier rounds joins level `q`, and
//! those placed in-neighbours become its MEDAG neighbour set `N_i^(j)`. The graph is
//! strongly `r`-robust w.r.t. `S_j` exactly when every node gets placed: a set left over is a
//! witness, since none of its members has `r` in-neighbours outside it. Adversaries are not
//! known in this phase.

use crate::graph::Graph;

/// One MEDAG: the levels and neighbour sets of one mode for one threshold.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Medag {
    pub mode: usize,
    pub threshold: usize,
    /// `Some(q)` for a node at level `q` (0 for sources), `None` for an unplaced node.
    pub level: Vec<Option<usize>>,
    /// `N_i^(j)`, sorted; empty for sources and unplaced nodes.
    pub neighbours: Vec<Vec<usize>>,
    /// The nodes that could not be placed: a non-empty subset of `V \ S_j` that is not
    /// `r`-reachable, or empty when the graph is strongly `r`-robust w.r.t. `S_j`.
    pub witness: Vec<usize>,
}

impl Medag {
    /// Builds the MEDAG of `mode` from `sources` (any order, duplicates ignored).
    pub fn build(graph: &Graph, mode: usize, sources: &[usize], threshold: usize) -> Self {
        let n = graph.len();
        let mut level: Vec<Option<usize>> = vec![None; n];
        for &s in sources {
            if s < n {
                level[s] = Some(0);
            }
        }
        let mut neighbours = vec![Vec::new(); n];
        let mut q = 0;
        loop {
            q += 1;
            let joining: Vec<usize> = (0..n)
                .filter(|&i| level[i].is_none())
                .filter(|&i| {
                    graph
                        .in_neighbours(i)
                        .iter()
                        .filter(|&&l| level[l].is_some())
                        .count()
                        >= threshold
                })
                .collect();
            if joining.is_empty() {
                break;
            }
            for &i in &joining {
                neighbours[i] = graph
                    .in_neighbours(i)
                    .iter()
                    .copied()
                    .filter(|&l| level[l].is_some())
                    .collect();
            }
            for &i in &joining {
                level[i] = Some(q);
            }
        }
        let witness = (0..n).filter(|&i| level[i].is_none()).collect();
        Self {
            mode,
            threshold,
            level,
            neighbours,
            witness,
        }
    }

    pub fn is_robust(&self) -> bool {
        self.witness.is_empty()
    }

    /// The deepest level reached.
    pub fn depth(&self) -> usize {
        self.level.iter().flatten().copied().max().unwrap_or(0)
    }

    /// The nodes of each level, `levels()[q]` sorted.
    pub fn levels(&self) -> Vec<Vec<usize>> {
        let mut out = vec![Vec::new(); self.depth() + 1];
        for (i, l) in self.level.iter().enumerate() {
            if let Some(q) = l {
                out[*q].push(i);
            }
        }
        out
    }
}

/// Definition: `set` is `r`-reachable when some member has at least `r` in-neighbours
/// outside it.
pub fn is_r_reachable(graph: &Graph, set: &[bool], r: usize) -> bool {
    (0..graph.len())
        .filter(|&i| set[i])
        .any(|i| graph.in_neighbours(i).iter().filter(|&&l| !set[l]).count() >= r)
}

/// A regular node with more than `f` compromised in-neighbours.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FLocalViolation {
    pub node: usize,
    pub compromised_neighbours: Vec<usize>,
}

/// The regular nodes whose neighbourhood holds more than `f` of `adversaries`; empty when
/// the set is f-local.
pub fn f_local_violations(graph: &Graph, adversaries: &[usize], f: usize) -> Vec<FLocalViolation> {
    let n = graph.len();
    let mut bad = vec![false; n];
    for &a in adversaries {
        if a < n {
            bad[a] = true;
        }
    }
    (0..n)
        .filter(|&i| !bad[i])
        .filter_map(|i| {
            let c: Vec<usize> = graph
                .in_neighbours(i)
                .iter()
                .copied()
                .filter(|&l| bad[l])
                .collect();
            (c.len() > f).then_some(FLocalViolation {
                node: i,
                compromised_neighbours: c,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn example_1_clique_with_two_sources_is_not_strongly_3_robust() {
        let g = Graph::complete(6).unwrap();
        let m = Medag::build(&g, 0, &[0, 1], 3);
        assert!(!m.is_robust());
        assert_eq!(m.witness, vec![2, 3, 4, 5]);
        let mut set = vec![false; 6];
        for &w in &m.witness {
            set[w] = true;
        }
        assert!(!is_r_reachable(&g, &set, 3));
        let ok = Medag::build(&g, 0, &[0, 1, 2], 3);
        assert!(ok.is_robust());
        assert_eq!(ok.levels(), vec![vec![0, 1, 2], vec![3, 4, 5]]);
        assert_eq!(ok.neighbours[4], vec![0, 1, 2]);
    }

    #[test]
    fn levels_follow_the_placement_rounds() {
        // 0,1,2 sources; 3 hears 0,1,2; 4 hears 1,2,3 (needs 3 placed first).
        let g = Graph::from_edges(5, &[(0, 3), (1, 3), (2, 3), (1, 4), (2, 4), (3, 4)]).unwrap();
        let m = Medag::build(&g, 0, &[0, 1, 2], 3);
        assert_eq!(m.level, vec![Some(0), Some(0), Some(0), Some(1), Some(2)]);
        assert_eq!(m.neighbours[4], vec![1, 2, 3]);
        assert_eq!(m.depth(), 2);
    }

    #[test]
    fn f_locality() {
        let g = Graph::complete(5).unwrap();
        assert!(f_local_violations(&g, &[0], 1).is_empty());
        let v = f_local_violations(&g, &[0, 1], 1);
        assert_eq!(v.len(), 3);
        assert_eq!(v[0].compromised_neighbours, vec![0, 1]);
    }
}
