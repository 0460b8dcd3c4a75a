//! A [`LinearCtls`] whose noise couples the equations of small groups only,
//! restated by blocks for the coupled-block path.
//!
//! Equations that share a noise component belong to one group (the
//! connected components of the equation–noise incidence of the `Fⱼ`). An
//! unknown whose column of `H` and whose `Fⱼ` touch the equations of one
//! group only is local to that group; the others are shared. With many
//! local unknowns the whole problem's normal equations are dense in all of
//! them (`O(L³)` per iteration on the sparse path), while by blocks they
//! are block-arrowhead and the solve is linear in the number of groups.

use crate::covariance::Covariance;
use crate::layout::ParameterLayout;
use crate::linear::{LinearBlocks, LinearCtls, StructureMatrix};
use crate::noise::NoiseMatrix;
use crate::solver::Solution;
use faer::{Mat, MatRef};

impl LinearBlocks {
    /// Unknowns local to some group needed before the block path pays
    /// (below it the whole problem's dense normal system costs less than
    /// the per-block work).
    pub const LOCAL_FROM: usize = 32;

    /// Equations of the largest group the block path takes (each block is
    /// solved by the dense formulas).
    pub const GROUP_UP_TO: usize = 256;

    /// Blocks stated directly: `blocks[b]` over block `b`'s unknowns of
    /// `layout` followed by its shared ones, the unknowns and noise
    /// components in block order (the solver checks each block's unknowns
    /// against the layout).
    ///
    /// # Errors
    /// A number of blocks other than the layout's.
    pub fn new(layout: ParameterLayout, blocks: Vec<LinearCtls>) -> crate::Result<Self> {
        if blocks.len() != layout.blocks() {
            return Err(crate::CtlsError::InvalidLayout {
                reason: format!(
                    "{} blocks stated for a layout of {}",
                    blocks.len(),
                    layout.blocks()
                ),
            });
        }
        let (l, k) = (layout.len(), blocks.iter().map(|b| b.q.dim()).sum());
        Ok(Self {
            layout,
            blocks,
            order: (0..l).collect(),
            position: (0..l).collect(),
            noise: (0..k).collect(),
            k,
        })
    }

    /// The block statement of a problem with `H`, `Z`, structure matrices
    /// `f` and diagonal `Q = diag(q)`, if its noise couples small groups
    /// of equations and at least [`LOCAL_FROM`](Self::LOCAL_FROM) unknowns
    /// are local to one group.
    pub(crate) fn of(h: MatRef<'_, f64>, z: &[f64], f: &[StructureMatrix], q: &[f64]) -> Option<Self> {
        let (n, l, k) = (h.nrows(), h.ncols(), q.len());
        // Equations sharing a noise component: union–find by component.
        let mut parent: Vec<usize> = (0..n).collect();
        let mut first_row: Vec<Option<usize>> = vec![None; k];
        for fj in f {
            for &(i, c, _) in fj.entries() {
                match first_row[c] {
                    None => first_row[c] = Some(i),
                    Some(r) => union(&mut parent, r, i),
                }
            }
        }
        let mut group_of = vec![usize::MAX; n];
        let mut groups = 0;
        for i in 0..n {
            let root = find(&mut parent, i);
            if group_of[root] == usize::MAX {
                group_of[root] = groups;
                groups += 1;
            }
            group_of[i] = group_of[root];
        }
        if groups < 2 {
            return None;
        }
        let mut rows: Vec<Vec<usize>> = vec![Vec::new(); groups];
        for (i, &g) in group_of.iter().enumerate() {
            rows[g].push(i);
        }
        if rows.iter().any(|r| r.len() > Self::GROUP_UP_TO) {
            return None;
        }
        // Each unknown's group, if its column and its Fⱼ stay in one.
        let home = |j: usize| -> Option<usize> {
            let mut g = None;
            let touched = (0..n)
                .filter(|&i| h[(i, j)] != 0.0)
                .chain(f[j].entries().iter().map(|e| e.0));
            for i in touched {
                match g {
                    None => g = Some(group_of[i]),
                    Some(o) if o != group_of[i] => return None,
                    _ => {}
                }
            }
            g
        };
        let homes: Vec<Option<usize>> = (0..l).map(home).collect();
        if homes.iter().flatten().count() < Self::LOCAL_FROM {
            return None;
        }
        let shared: Vec<usize> = (0..l).filter(|&j| homes[j].is_none()).collect();
        let mut local: Vec<Vec<usize>> = vec![Vec::new(); groups];
        for (j, g) in homes.iter().enumerate() {
            if let Some(g) = g {
                local[*g].push(j);
            }
        }
        let order: Vec<usize> = local.iter().flatten().chain(&shared).copied().collect();
        let mut position = vec![0; l];
        for (p, &j) in order.iter().enumerate() {
            position[j] = p;
        }
        // Each group's noise components, in their original order.
        let mut comps: Vec<Vec<usize>> = vec![Vec::new(); groups];
        for (c, r) in first_row.iter().enumerate() {
            if let Some(r) = r {
                comps[group_of[*r]].push(c);
            }
        }
        let mut row_in = vec![0; n];
        let mut comp_in = vec![0; k];
        let mut blocks = Vec::with_capacity(groups);
        for g in 0..groups {
            for (a, &i) in rows[g].iter().enumerate() {
                row_in[i] = a;
            }
            for (a, &c) in comps[g].iter().enumerate() {
                comp_in[c] = a;
            }
            let columns: Vec<usize> = local[g].iter().chain(&shared).copied().collect();
            let (nb, kb) = (rows[g].len(), comps[g].len());
            let hb = Mat::from_fn(nb, columns.len(), |a, b| h[(rows[g][a], columns[b])]);
            let zb = rows[g].iter().map(|&i| z[i]).collect();
            let restrict = |fj: &StructureMatrix| {
                let entries = fj
                    .entries()
                    .iter()
                    .filter(|e| group_of[e.0] == g)
                    .map(|&(i, c, v)| (row_in[i], comp_in[c], v))
                    .collect();
                StructureMatrix::from_triplets(nb, kb, entries)
            };
            let fb = columns
                .iter()
                .chain(std::iter::once(&l))
                .map(|&j| restrict(&f[j]))
                .collect::<crate::Result<Vec<_>>>()
                .ok()?;
            let qb = NoiseMatrix::Diagonal(comps[g].iter().map(|&c| q[c]).collect());
            blocks.push(LinearCtls::new(hb, zb, fb, qb).ok()?);
        }
        let sizes: Vec<usize> = local.iter().map(Vec::len).collect();
        Some(Self {
            layout: ParameterLayout::from_block_sizes(&sizes, shared.len()),
            blocks,
            order,
            position,
            noise: comps.into_iter().flatten().collect(),
            k,
        })
    }

    /// The block statement's layout: each group's local unknowns, then
    /// the shared ones.
    pub fn layout(&self) -> &ParameterLayout {
        &self.layout
    }

    /// Group `b`'s equations over its local unknowns and the shared ones.
    pub fn block(&self, b: usize) -> &LinearCtls {
        &self.blocks[b]
    }

    /// Original unknowns in the block statement's order.
    pub fn to_blocks(&self, x: &[f64]) -> Vec<f64> {
        self.order.iter().map(|&j| x[j]).collect()
    }

    /// Unknowns of the block statement in the original order.
    pub fn from_blocks(&self, x: &[f64]) -> Vec<f64> {
        self.position.iter().map(|&p| x[p]).collect()
    }

    /// A solution of the block statement in the original unknowns and
    /// noise components (a component no equation carries is 0).
    pub(crate) fn solution_from_blocks(&self, mut s: Solution) -> Solution {
        s.x = self.from_blocks(&s.x);
        if !s.perturbation.is_empty() {
            let mut e = vec![0.0; self.k];
            for (v, &c) in s.perturbation.iter().zip(&self.noise) {
                e[c] = *v;
            }
            s.perturbation = e;
        }
        s.covariance = s.covariance.map(|c| self.covariance_from_blocks(&c));
        s
    }

    /// A covariance of the block statement in the original unknowns.
    pub(crate) fn covariance_from_blocks(&self, c: &Covariance) -> Covariance {
        c.restrict(&self.position)
    }
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

fn union(parent: &mut [usize], a: usize, b: usize) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        parent[ra.max(rb)] = ra.min(rb);
    }
}
