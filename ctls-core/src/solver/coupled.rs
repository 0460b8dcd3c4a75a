//! The CTLS cost of a [`CoupledBlockProblem`]: the general (dense)
//! formulas of `objective.rs` on each block's own equations and noise,
//! summed into the block-arrowhead normal equations. Work and memory are
//! linear in the number of blocks (cubic in a block's size).

use crate::coupled::CoupledBlockProblem;
use crate::error::{Breakdown, CtlsError, Result};
use crate::layout::ParameterLayout;
use crate::noise::Weighting;
use crate::problem::CtlsProblem;
use crate::solver::objective::{DenseObjective, Objective, Use, dense_objective};
use crate::solver::options::Curvature;
use crate::solver::system::{BlockPlace, DenseSystem, NormalSystem};

/// Scratch of one block's pass: its unknowns gathered, its gradient and
/// Gauss–Newton diagonal, its dense system, and the parts scattered from
/// it (`D_b` column-major, `C_b` row-major, `S` column-major: the layouts
/// of [`NormalSystem::add_block`] and [`NormalSystem::add_shared`]).
struct BlockScratch {
    x: Vec<f64>,
    g: Vec<f64>,
    gn: Vec<f64>,
    sys: DenseSystem,
    info: DenseSystem,
    d: Vec<f64>,
    c: Vec<f64>,
    sh: Vec<f64>,
}

impl BlockScratch {
    fn new() -> Self {
        Self {
            x: Vec::new(),
            g: Vec::new(),
            gn: Vec::new(),
            sys: DenseSystem::new(0),
            info: DenseSystem::new(0),
            d: Vec::new(),
            c: Vec::new(),
            sh: Vec::new(),
        }
    }

    /// Sized for a block of `nb` unknowns and `s` shared ones, `x_b`
    /// gathered from `x`.
    fn load(&mut self, layout: &ParameterLayout, b: usize, x: &[f64]) -> BlockPlace {
        let (local, s) = (layout.block(b), layout.shared());
        let nb = local.len();
        let m = nb + s;
        self.x.clear();
        self.x.extend_from_slice(&x[local.clone()]);
        self.x.extend_from_slice(&x[layout.shared_start()..]);
        self.g.resize(m, 0.0);
        self.gn.resize(m, 0.0);
        if self.sys.dim() != m {
            self.sys = DenseSystem::new(m);
            self.info = DenseSystem::new(m);
        }
        self.d.resize(nb * nb, 0.0);
        self.c.resize(nb * s, 0.0);
        self.sh.resize(s * s, 0.0);
        BlockPlace {
            block: b,
            start: local.start,
            size: nb,
        }
    }

    /// Adds the block's dense `m × m` matrix `from` to `to`'s `D_b`, `C_b`
    /// and `S`.
    fn scatter<S: NormalSystem>(&mut self, place: BlockPlace, from: Which, to: &mut S) {
        let nb = place.size;
        let src = match from {
            Which::System => &self.sys,
            Which::Information => &self.info,
        };
        let s = src.dim() - nb;
        for k in 0..nb {
            for j in 0..nb {
                self.d[j + k * nb] = src.at(j, k);
            }
            for q in 0..s {
                self.c[k * s + q] = src.at(nb + q, k);
            }
        }
        for k in 0..s {
            for j in 0..s {
                self.sh[j + k * s] = src.at(nb + j, nb + k);
            }
        }
        if nb > 0 {
            to.add_block(place, &self.d, &self.c);
        }
        if s > 0 {
            to.add_shared(&self.sh);
        }
    }
}

#[derive(Clone, Copy)]
enum Which {
    System,
    Information,
}

/// The CTLS cost of a [`CoupledBlockProblem`], assembled into any
/// [`NormalSystem`].
pub(crate) struct CoupledObjective<'p, P: ?Sized, S> {
    problem: &'p P,
    weighting: Weighting,
    scratch: BlockScratch,
    _system: std::marker::PhantomData<fn() -> S>,
}

impl<'p, P: CoupledBlockProblem + ?Sized, S: NormalSystem> CoupledObjective<'p, P, S> {
    /// Checks every block's statement (its unknowns, its noise covariance
    /// and weighting) and, for a minimisation, that there are as many
    /// equations as unknowns.
    pub(crate) fn new(problem: &'p P, weighting: Weighting, purpose: Use) -> Result<Self> {
        let layout = problem.layout();
        let mut equations = 0;
        for b in 0..layout.blocks() {
            let block = problem.block(b);
            let d = block.dimensions();
            let expected = layout.block(b).len() + layout.shared();
            if d.parameters != expected {
                return Err(CtlsError::InvalidLayout {
                    reason: format!(
                        "block {b} is stated over {} unknowns, but it has {} of its own and {} shared",
                        d.parameters,
                        layout.block(b).len(),
                        layout.shared()
                    ),
                });
            }
            dense_objective(&block, weighting, Use::Evaluate)?;
            equations += d.equations;
        }
        if purpose == Use::Minimise && equations < layout.len() {
            return Err(CtlsError::NotIdentifiable {
                equations,
                unknowns: layout.len(),
            });
        }
        Ok(Self {
            problem,
            weighting,
            scratch: BlockScratch::new(),
            _system: std::marker::PhantomData,
        })
    }

    /// Block `b`'s dense objective (its weighting checked in `new`).
    fn block_objective<'b, B: CtlsProblem>(&self, block: &'b B) -> Result<DenseObjective<'b, B>, Breakdown> {
        dense_objective(block, self.weighting, Use::Evaluate).map_err(|_| Breakdown::NonFiniteEvaluation)
    }
}

impl<P: CoupledBlockProblem + ?Sized, S: NormalSystem> Objective for CoupledObjective<'_, P, S> {
    type System = S;

    fn layout(&self) -> &ParameterLayout {
        self.problem.layout()
    }

    fn cost(&mut self, x: &[f64]) -> Result<f64, Breakdown> {
        let layout = self.problem.layout();
        let mut f = 0.0;
        for b in 0..layout.blocks() {
            let block = self.problem.block(b);
            let mut obj = self.block_objective(&block)?;
            self.scratch.load(layout, b, x);
            f += obj.cost(&self.scratch.x)?;
        }
        Ok(f)
    }

    fn linearize(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut S,
        gn_diag: &mut [f64],
    ) -> Result<f64, Breakdown> {
        self.linearize_blocks(x, curvature, g, sys, gn_diag, None)
    }

    fn linearize_with_information(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut S,
        gn_diag: &mut [f64],
        info: &mut S,
    ) -> Result<f64, Breakdown> {
        self.linearize_blocks(x, curvature, g, sys, gn_diag, Some(info))
    }

    fn information(&mut self, x: &[f64], info: &mut S, middle: Option<&mut S>) -> Result<(), Breakdown> {
        let layout = self.problem.layout();
        info.clear();
        let mut middle = middle;
        if let Some(m) = middle.as_deref_mut() {
            m.clear();
        }
        for b in 0..layout.blocks() {
            let block = self.problem.block(b);
            let mut obj = self.block_objective(&block)?;
            let place = self.scratch.load(layout, b, x);
            let sc = &mut self.scratch;
            obj.information(&sc.x, &mut sc.info, middle.is_some().then_some(&mut sc.sys))?;
            sc.scatter(place, Which::Information, info);
            if let Some(m) = middle.as_deref_mut() {
                sc.scatter(place, Which::System, m);
            }
        }
        Ok(())
    }

    fn perturbation(&mut self, x: &[f64]) -> Result<Vec<f64>, Breakdown> {
        let layout = self.problem.layout();
        let mut e = Vec::new();
        for b in 0..layout.blocks() {
            let block = self.problem.block(b);
            let mut obj = self.block_objective(&block)?;
            self.scratch.load(layout, b, x);
            e.extend(obj.perturbation(&self.scratch.x)?);
        }
        Ok(e)
    }
}

impl<P: CoupledBlockProblem + ?Sized, S: NormalSystem> CoupledObjective<'_, P, S> {
    /// Every block linearised and summed; with `info`, its information
    /// matrix from the same evaluation.
    fn linearize_blocks(
        &mut self,
        x: &[f64],
        curvature: Curvature,
        g: &mut [f64],
        sys: &mut S,
        gn_diag: &mut [f64],
        mut info: Option<&mut S>,
    ) -> Result<f64, Breakdown> {
        let layout = self.problem.layout();
        let (shared, s) = (layout.shared_start(), layout.shared());
        sys.clear();
        g.fill(0.0);
        gn_diag.fill(0.0);
        if let Some(i) = info.as_deref_mut() {
            i.clear();
        }
        let mut f = 0.0;
        for b in 0..layout.blocks() {
            let block = self.problem.block(b);
            let mut obj = self.block_objective(&block)?;
            let place = self.scratch.load(layout, b, x);
            let sc = &mut self.scratch;
            f += obj.linearize(&sc.x, curvature, &mut sc.g, &mut sc.sys, &mut sc.gn)?;
            let nb = place.size;
            for k in 0..nb {
                g[place.start + k] += sc.g[k];
                gn_diag[place.start + k] += sc.gn[k];
            }
            for q in 0..s {
                g[shared + q] += sc.g[nb + q];
                gn_diag[shared + q] += sc.gn[nb + q];
            }
            sc.scatter(place, Which::System, sys);
            if let Some(i) = info.as_deref_mut() {
                obj.information(&sc.x, &mut sc.info, None)?;
                sc.scatter(place, Which::Information, i);
            }
        }
        Ok(f)
    }
}
