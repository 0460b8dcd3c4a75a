//! Where everything of an arrowhead system lives, and the memory solves
//! reuse.

use std::sync::Arc;

use crate::layout::ParameterLayout;

/// The owner of a shared unknown.
pub(super) const SHARED: u32 = u32::MAX;

/// Where everything lives in an [`ArrowheadSystem`]: fixed by the layout
/// and shared by every system of one solve.
#[derive(Debug)]
pub(crate) struct Structure {
    /// Block of each unknown (`SHARED` for shared ones) and its index in
    /// the block (or among the shared unknowns).
    pub(super) owner: Vec<u32>,
    pub(super) local: Vec<u32>,
    /// First unknown and size of each block.
    pub(super) start: Vec<usize>,
    pub(super) size: Vec<usize>,
    pub(super) shared_start: usize,
    pub(super) s: usize,
    /// Offsets of each block's `D` (`n²`, lower triangle used) and `C`
    /// (`n × s`, row-major: the couplings of one local unknown are
    /// contiguous) storage within their regions.
    pub(super) d_off: Vec<usize>,
    pub(super) c_off: Vec<usize>,
    /// Start of the `C` and `S` regions in the matrix storage, and its
    /// length.
    pub(super) c0: usize,
    pub(super) s0: usize,
    pub(super) len: usize,
    /// The layout it was built for (the key of its reuse).
    pub(super) layout: ParameterLayout,
}

impl Structure {
    pub(super) fn new(layout: &ParameterLayout) -> Self {
        let n = layout.len();
        let s = layout.shared();
        let mut owner = vec![SHARED; n];
        let mut local = vec![0u32; n];
        let blocks = layout.blocks();
        let (mut start, mut size) = (Vec::with_capacity(blocks), Vec::with_capacity(blocks));
        let (mut d_off, mut c_off) = (Vec::with_capacity(blocks), Vec::with_capacity(blocks));
        let (mut dn, mut cn) = (0, 0);
        for b in 0..blocks {
            let r = layout.block(b);
            for (k, i) in r.clone().enumerate() {
                owner[i] = b as u32;
                local[i] = k as u32;
            }
            start.push(r.start);
            size.push(r.len());
            d_off.push(dn);
            c_off.push(cn);
            dn += r.len() * r.len();
            cn += r.len() * s;
        }
        let shared_start = layout.shared_start();
        for k in 0..s {
            local[shared_start + k] = k as u32;
        }
        Self {
            owner,
            local,
            start,
            size,
            shared_start,
            s,
            d_off,
            c_off,
            c0: dn,
            s0: dn + cn,
            len: dn + cn + s * s,
            layout: layout.clone(),
        }
    }
}

/// Memory that one solve leaves for the next: the structures of the last
/// few layouts and the storage of the systems it no longer needs.
///
/// A caller that runs many solves (the radar estimator runs five per case
/// on two layouts) passes one workspace to all of them
/// ([`CtlsSolver::solve_separable_in`](crate::CtlsSolver::solve_separable_in));
/// building every structure and allocating (and zeroing) every system
/// afresh costs a few per cent of a small solve, and at large sizes the
/// fresh pages cost kernel time. Stored matrices are never read before they
/// are cleared or written, so results do not depend on what a workspace
/// held. A workspace is `Send`: one per thread.
#[derive(Debug, Default)]
pub struct Workspace {
    structures: Vec<Arc<Structure>>,
    storage: Vec<Storage>,
}

/// The four arrays of an arrowhead system.
#[derive(Debug)]
pub(super) struct Storage {
    pub(super) a: Vec<f64>,
    pub(super) fd: Vec<f64>,
    pub(super) fy: Vec<f64>,
    pub(super) fs: Vec<f64>,
}

impl Storage {
    fn bytes(&self) -> usize {
        8 * (self.a.len() + self.fd.len() + self.fy.len() + self.fs.len())
    }
}

const KEPT_STRUCTURES: usize = 4;
const KEPT_SYSTEMS: usize = 8;
/// Only small systems' storage is kept (for large ones the allocation is
/// noise against the solve, and keeping it would raise the peak memory of
/// the next stage, whose layout differs).
const KEPT_SYSTEM_BYTES: usize = 1 << 20;

impl Workspace {
    /// An empty workspace.
    pub fn new() -> Self {
        Self::default()
    }

    /// The structure of `layout`, reused when it was built recently.
    pub(super) fn structure_for(&mut self, layout: &ParameterLayout) -> Arc<Structure> {
        if let Some(st) = self.structures.iter().find(|st| st.layout == *layout) {
            return Arc::clone(st);
        }
        let st = Arc::new(Structure::new(layout));
        if self.structures.len() == KEPT_STRUCTURES {
            self.structures.remove(0);
        }
        self.structures.push(Arc::clone(&st));
        st
    }

    /// Storage for a system of structure `st`: reused if a recycled system
    /// of the same sizes left some, fresh (zeroed) otherwise.
    pub(super) fn storage_for(&mut self, st: &Structure) -> Storage {
        let (dn, cn, s) = (st.c0, st.s0 - st.c0, st.s);
        let fits =
            |g: &Storage| g.a.len() == st.len && g.fd.len() == dn && g.fy.len() == cn && g.fs.len() == s * s;
        match self.storage.iter().position(fits) {
            Some(i) => self.storage.swap_remove(i),
            None => Storage {
                a: vec![0.0; st.len],
                fd: vec![0.0; dn],
                fy: vec![0.0; cn],
                fs: vec![0.0; s * s],
            },
        }
    }

    /// Keeps a system's storage for a later one (if it is small and there
    /// is room).
    pub(super) fn recycle(&mut self, storage: Storage) {
        if self.storage.len() < KEPT_SYSTEMS && storage.bytes() <= KEPT_SYSTEM_BYTES {
            self.storage.push(storage);
        }
    }
}
