//! [`SparseSystem`]: pattern, ordering, assembly, factorisation and solves of a damping
//! system (module docs of `damping`).

use super::{lower_csc, Dof, DofMap};
use crate::error::{Error, Result};
use crate::space::Vector;
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, MatMut, Par, Side};

/// How much linear-algebra work an implicit integrator has done.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolverStats {
    /// Symbolic analyses (pattern changes).
    pub symbolic: u64,
    /// Numeric factorisations.
    pub numeric: u64,
    /// Unknowns of the last system.
    pub unknowns: usize,
    /// Stored lower-triangle entries of the last matrix.
    pub nonzeros: usize,
    /// Entries of the last Cholesky factor.
    pub factor_entries: usize,
    /// Whether the last symbolic analysis kept the nested-dissection ordering (else AMD).
    pub nested_dissection: bool,
    /// Cumulative seconds assembling matrix and right-hand side.
    pub assemble_s: f64,
    /// Cumulative seconds in pattern builds and symbolic analyses.
    pub symbolic_s: f64,
    /// Cumulative seconds in numeric factorisations.
    pub numeric_s: f64,
    /// Cumulative seconds in triangular solves.
    pub solve_s: f64,
    /// Steps solved by conjugate gradients preconditioned with an earlier factor.
    pub reused_factor_solves: u64,
    /// Their conjugate-gradient iterations in total (with the iterative solver, all
    /// iterations).
    pub cg_iterations: u64,
    /// Steps solved by preconditioned conjugate gradients alone (the iterative solver: no
    /// factorisation).
    pub iterative_solves: u64,
    /// Cumulative seconds building the multigrid hierarchy (the iterative solver with the
    /// multigrid preconditioner; included in `solve_s`).
    pub multigrid_setup_s: f64,
    /// Levels of the last multigrid hierarchy (0 without it).
    pub multigrid_levels: usize,
    /// The iterative solver's estimate of the preconditioned condition number
    /// `kappa(M^-1 C)` at its last solve (dimensionless; 0 before any iteration), from the
    /// Lanczos tridiagonal matrix of its conjugate-gradient coefficients: a lower bound
    /// that tightens with the iterations (the extreme Ritz values converge first). The
    /// iterations to a relative residual `tol` grow like `sqrt(kappa) ln(2 / tol) / 2`,
    /// so it tells a slow solve's cause (a nearly floppy or large specimen) from a
    /// poor starting guess.
    pub cg_condition: f64,
    /// Bytes one iteration of the iterative solver's last solve streams from memory (an
    /// estimate from the stored sizes: the product with the matrix, the preconditioner —
    /// the inverted blocks, or every level of the V-cycle — and the vector passes; 0
    /// before an iterative solve): the iteration's cost on a machine whose memory
    /// bandwidth bounds it (docs/performance.md).
    pub bytes_per_iteration: usize,
}

/// Entry of a contact block that is not stored (upper triangle, or prescribed on both
/// sides).
pub(crate) const NONE: u32 = u32::MAX;
/// Entry of a contact block that couples an unknown to a prescribed velocity: it goes to
/// the right-hand side.
pub(crate) const COUPLED: u32 = u32::MAX - 1;

/// Scratch of [`SparseSystem::compute_slots`]: the contacts (the pairs the slots are
/// for, while `valid`; `next` the incoming ones of [`SparseSystem::update_slots`]), each
/// particle's contacts (`start`, `incident`, `fill`), each unknown's particle columns
/// (`owner_start`, `owners`) and the slot of each row in the current column (`at`).
#[derive(Debug, Clone, Default)]
struct SlotScratch {
    pairs: Vec<[u32; 2]>,
    next: Vec<[u32; 2]>,
    valid: bool,
    start: Vec<u32>,
    incident: Vec<u32>,
    fill: Vec<u32>,
    owner_start: Vec<u32>,
    owners: Vec<u32>,
    at: Vec<u32>,
}

/// Fill-reducing ordering of the symbolic analysis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum OrderingPolicy {
    /// Approximate minimum degree only, faer's default supernodal choice.
    Amd,
    /// Geometric nested dissection of the particle positions and AMD, the sparser factor
    /// kept; supernodal from 500 unknowns on (measured 1.55x faster per step on the
    /// 1056-disk paper experiment, 2200 unknowns).
    BestOfNestedDissectionAndAmd,
    /// The pattern only, no symbolic factorisation (the iterative solver).
    PatternOnly,
}

/// A sparse symmetric positive definite damping system: lower-triangle pattern over a set
/// of particle pairs, each contact's entry positions, values, factor, workspace, and the
/// conjugate-gradient buffers of factor reuse.
#[derive(Default)]
pub(crate) struct SparseSystem {
    ndof: usize,
    symbolic: Option<SymbolicSparseColMat<usize>>,
    chol: Option<SymbolicCholesky<usize>>,
    /// Lower-triangle values of the assembled matrix.
    pub values: Vec<f64>,
    /// Position of each unknown's diagonal entry in `values`.
    pub diag: Vec<usize>,
    /// Per contact, `(2 comps)^2` entry positions (or [`NONE`], [`COUPLED`]).
    slots: Vec<u32>,
    l_values: Vec<f64>,
    mem: Option<MemBuffer>,
    mem_cols: usize,
    /// Counters and timings.
    pub stats: SolverStats,
    /// Relative residual tolerance for reusing the last factor as a preconditioner.
    pub reuse_tol: Option<f64>,
    /// `l_values` holds a factor of the current pattern.
    factor_valid: bool,
    cg: [Vec<f64>; 5],
    /// Relative residual and iteration budget of the iterative solver (no factor).
    pub iterative: Option<(f64, usize)>,
    /// The last iterative solution (the next solve's starting guess).
    warm: Vec<f64>,
    /// The iterative solver's operator (full rows, nested-dissection numbering, block
    /// preconditioner) and scratch.
    cg_op: Option<super::pcg::CgOperator>,
    pcg: [Vec<f64>; 8],
    /// Scratch of `compute_slots`.
    slot_scratch: SlotScratch,
    /// Precondition the iterative solver by smoothed-aggregation multigrid (else block
    /// Jacobi).
    pub multigrid: bool,
    /// The multigrid hierarchy's level-0 description (rebuilt with the pattern).
    mg: Option<super::amg::Multigrid>,
    /// Worker threads of the iterative solver (the simulation's pool).
    pub pool: Option<std::sync::Arc<rayon::ThreadPool>>,
}

impl std::fmt::Debug for SparseSystem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SparseSystem")
            .field("unknowns", &self.ndof)
            .field("factor_entries", &self.stats.factor_entries)
            .field("factor_reuse_tolerance", &self.reuse_tol)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// The `(row, column)` dofs of entry `e` of the block of particle pair `(pi, pj)`.
#[inline]
fn entry(dofs: &DofMap, pi: usize, pj: usize, e: usize) -> (Dof, Dof) {
    let c = dofs.comps;
    let w = 2 * c;
    let (row, col) = (e / w, e % w);
    let pa = [pi, pj];
    (
        dofs.get(pa[row / c], row % c),
        dofs.get(pa[col / c], col % c),
    )
}

impl SparseSystem {
    /// Builds the pattern of `dofs` over the particle `pairs` (every diagonal entry, and
    /// every free-free entry of each pair's block; a pair `(i, i)` covers particle `i`'s
    /// own block) and its symbolic analysis with `ordering` (`positions` for nested
    /// dissection). Contact slots must be recomputed afterwards ([`Self::compute_slots`]).
    pub fn build<V: Vector>(
        &mut self,
        dofs: &DofMap,
        pairs: &[(u32, u32)],
        ordering: OrderingPolicy,
        positions: &[V],
    ) -> Result<()> {
        let t = std::time::Instant::now();
        let r = self.build_inner(dofs, pairs, ordering, positions);
        self.stats.symbolic_s += t.elapsed().as_secs_f64();
        r
    }

    fn build_inner<V: Vector>(
        &mut self,
        dofs: &DofMap,
        pairs: &[(u32, u32)],
        ordering: OrderingPolicy,
        positions: &[V],
    ) -> Result<()> {
        let nd = dofs.ndof;
        let w = 2 * dofs.comps;
        self.slot_scratch.valid = false;
        let mut entries: Vec<(u32, u32)> = (0..nd as u32).map(|d| (d, d)).collect();
        for &(i, j) in pairs {
            for e in 0..w * w {
                if let (Dof::Free(r), Dof::Free(col)) = entry(dofs, i as usize, j as usize, e) {
                    if r >= col {
                        entries.push((col, r));
                    }
                }
            }
        }
        let (col_ptr, row_idx) = lower_csc(&mut entries, nd);
        // Rows are sorted within each column of the lower triangle: the diagonal comes first.
        self.diag = (0..nd).map(|d| col_ptr[d]).collect();
        self.values.clear();
        self.values.resize(row_idx.len(), 0.0);
        self.stats.nonzeros = row_idx.len();
        self.stats.unknowns = nd;
        let symbolic = SymbolicSparseColMat::<usize>::new_checked(nd, nd, col_ptr, None, row_idx);
        let err = |_| Error::OutOfMemory {
            what: "symbolic Cholesky of the damping matrix",
        };
        if ordering == OrderingPolicy::PatternOnly {
            let (fwd, _) = dof_ordering(dofs, pairs, positions);
            // Preconditioner blocks: a particle's translations, its spins, each shared
            // (platen) unknown alone.
            let block = dofs.blocks();
            let op =
                super::pcg::CgOperator::new(symbolic.col_ptr(), symbolic.row_idx(), &fwd, &block);
            self.mg = self.multigrid.then(|| {
                super::amg::Multigrid::new(dof_kinds(dofs, positions, op.fwd()), dofs.dim)
            });
            self.cg_op = Some(op);
            self.l_values = vec![];
            self.stats.factor_entries = 0;
            self.mem = None;
            self.chol = None;
            self.symbolic = Some(symbolic);
            self.ndof = nd;
            self.stats.symbolic += 1;
            self.factor_valid = false;
            return Ok(());
        }
        let chol = match ordering {
            OrderingPolicy::PatternOnly => unreachable!("returned above"),
            OrderingPolicy::Amd => factorize_symbolic_cholesky(
                symbolic.as_ref(),
                Side::Lower,
                SymmetricOrdering::Amd,
                CholeskySymbolicParams::default(),
            )
            .map_err(err)?,
            OrderingPolicy::BestOfNestedDissectionAndAmd => {
                let params = CholeskySymbolicParams {
                    supernodal_flop_ratio_threshold: if nd >= 500 {
                        SupernodalThreshold::FORCE_SUPERNODAL
                    } else {
                        SupernodalThreshold::AUTO
                    },
                    ..Default::default()
                };
                let (fwd, inv) = dof_ordering(dofs, pairs, positions);
                // Geometric nested dissection (25-35 % less fill than AMD on the peer
                // lattice, 1.7-2.7x faster factorisation) and approximate minimum degree
                // (7 % less fill on a 16,000-disk disordered packing): the symbolic
                // analyses are cheap next to the factorisations they save.
                let nd_order = SymmetricOrdering::Custom(PermRef::new_checked(&fwd, &inv, nd));
                let by_nd =
                    factorize_symbolic_cholesky(symbolic.as_ref(), Side::Lower, nd_order, params)
                        .map_err(err)?;
                let by_amd = factorize_symbolic_cholesky(
                    symbolic.as_ref(),
                    Side::Lower,
                    SymmetricOrdering::Amd,
                    params,
                )
                .map_err(err)?;
                self.stats.nested_dissection = by_nd.len_val() <= by_amd.len_val();
                if self.stats.nested_dissection {
                    by_nd
                } else {
                    by_amd
                }
            }
        };
        self.l_values.clear();
        self.l_values.resize(chol.len_val(), 0.0);
        self.stats.factor_entries = chol.len_val();
        self.mem = None;
        self.chol = Some(chol);
        self.reserve_solves(1)?;
        self.symbolic = Some(symbolic);
        self.ndof = nd;
        self.stats.symbolic += 1;
        self.factor_valid = false;
        Ok(())
    }

    /// Workspace for a factorisation and solves with `ncols` right-hand sides.
    fn reserve_solves(&mut self, ncols: usize) -> Result<()> {
        if self.mem.is_some() && self.mem_cols >= ncols {
            return Ok(());
        }
        let Some(chol) = self.chol.as_ref() else {
            return Err(Error::NotFactorised {
                what: "damping system workspace",
            });
        };
        let req = StackReq::any_of(&[
            chol.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
            chol.solve_in_place_scratch::<f64>(ncols, Par::Seq),
        ]);
        self.mem = Some(MemBuffer::try_new(req).map_err(|_| Error::OutOfMemory {
            what: "Cholesky workspace of the damping matrix",
        })?);
        self.mem_cols = ncols;
        Ok(())
    }

    /// Where each contact's block entries go in `values` (or that they couple to a
    /// prescribed velocity, or drop out), for the contacts `pairs` in order.
    ///
    /// Column by column, without a search: each unknown's column is scattered once into a
    /// row-to-slot map, from which the entries of every particle column it is (one, or
    /// every particle of a rigid group for the group's shared unknown) are read: the
    /// particle's own block and the blocks of each contact it has (the binary searches
    /// per entry this replaces were most of the step's bookkeeping at 1e5 spheres). The
    /// pattern holds every contact's pairs, so each entry read is one the column has just
    /// written.
    pub fn compute_slots(&mut self, dofs: &DofMap, pairs: impl Iterator<Item = (usize, usize)>) {
        let Some(sym) = self.symbolic.as_ref() else {
            return;
        };
        let (col_ptr, row_idx) = (sym.col_ptr(), sym.row_idx());
        let c = dofs.comps;
        let w = 2 * c;
        let particles = dofs.dof.len() / c.max(1);
        let scratch = &mut self.slot_scratch;
        scratch.pairs.clear();
        scratch
            .pairs
            .extend(pairs.map(|(i, j)| [i as u32, j as u32]));
        let pairs = &scratch.pairs;
        // Each particle's contacts as `2 k + side` (its side of pair `k`), by particle.
        let contacts_of = |k: usize| {
            pairs[k]
                .iter()
                .enumerate()
                .map(move |(side, &i)| (i as usize, (2 * k + side) as u32))
        };
        let (start, incident) = (&mut scratch.start, &mut scratch.incident);
        bucket(
            particles,
            (0..pairs.len()).flat_map(contacts_of),
            start,
            incident,
            &mut scratch.fill,
        );
        // The particle columns (`b c + q`) of each free unknown, by unknown: one each, or
        // every particle of a rigid group for the group's shared unknown, whose column is
        // then scattered once.
        let nd = self.ndof;
        let free_columns = (0..particles)
            .filter(|&b| start[b + 1] > start[b])
            .flat_map(|b| (0..c).map(move |q| (b, q)))
            .filter_map(|(b, q)| match dofs.get(b, q) {
                Dof::Free(col) => Some((col as usize, (b * c + q) as u32)),
                Dof::Fixed(_) => None,
            });
        let (owner_start, owners) = (&mut scratch.owner_start, &mut scratch.owners);
        bucket(nd, free_columns, owner_start, owners, &mut scratch.fill);
        let at = &mut scratch.at;
        at.resize(nd, NONE);
        let mut slots = std::mem::take(&mut self.slots);
        slots.clear();
        slots.resize(pairs.len() * w * w, NONE);
        // Column q of particle b's contacts, its unknown `col`, with `at` holding the
        // column's slots when `col` is free.
        let column = |slots: &mut [u32], at: &[u32], b: usize, q: usize, col: Dof| {
            // The slot of entry (row dof, this column).
            let slot = |row: Dof| -> u32 {
                match (row, col) {
                    (Dof::Free(r), Dof::Free(cl)) if r >= cl => {
                        debug_assert_eq!(row_idx[at[r as usize] as usize], r as usize);
                        at[r as usize]
                    }
                    (Dof::Free(_), Dof::Fixed(_)) => COUPLED,
                    _ => NONE,
                }
            };
            for &e in &incident[start[b] as usize..start[b + 1] as usize] {
                let (k, side) = (e as usize / 2, e as usize % 2);
                let other = pairs[k][1 - side] as usize;
                let base = k * w * w;
                for p in 0..c {
                    // Row p of this particle's own block, and of the other's block with it.
                    slots[base + (side * c + p) * w + side * c + q] = slot(dofs.get(b, p));
                    slots[base + ((1 - side) * c + p) * w + side * c + q] =
                        slot(dofs.get(other, p));
                }
            }
        };
        for col in 0..nd {
            let mine = &owners[owner_start[col] as usize..owner_start[col + 1] as usize];
            if mine.is_empty() {
                continue;
            }
            let (s, e) = (col_ptr[col], col_ptr[col + 1]);
            for (k, &r) in row_idx[s..e].iter().enumerate() {
                at[r] = (s + k) as u32;
            }
            for &bq in mine {
                let (b, q) = (bq as usize / c, bq as usize % c);
                column(&mut slots, at, b, q, Dof::Free(col as u32));
            }
        }
        // Prescribed columns: couplings to the right-hand side (no slot to look up).
        for b in (0..particles).filter(|&b| start[b + 1] > start[b]) {
            for q in 0..c {
                if let col @ Dof::Fixed(_) = dofs.get(b, q) {
                    column(&mut slots, at, b, q, col);
                }
            }
        }
        self.slots = slots;
        self.slot_scratch.valid = true;
    }

    /// The slot of entry `e` of the block of particle pair `(i, j)` by a search of its
    /// column ([`Self::compute_slots`]'s result for one entry); `None` when the pattern
    /// does not hold it.
    fn search_slot(&self, dofs: &DofMap, (i, j): (usize, usize), e: usize) -> Option<u32> {
        let sym = self.symbolic.as_ref()?;
        Some(match entry(dofs, i, j, e) {
            (Dof::Free(r), Dof::Free(col)) if r >= col => {
                let (s, t) = (sym.col_ptr()[col as usize], sym.col_ptr()[col as usize + 1]);
                (s + sym.row_idx()[s..t].binary_search(&(r as usize)).ok()?) as u32
            }
            (Dof::Free(_), Dof::Fixed(_)) => COUPLED,
            _ => NONE,
        })
    }

    /// Brings the slots up to date after the contacts changed and the pattern did not
    /// (the same slots as [`Self::compute_slots`]): a contact whose pair is the one the
    /// slots had at its index keeps them, the others (formed, or moved by a removal that
    /// swapped the last contact in) are searched entry by entry. When more than an eighth
    /// of the contacts changed, or the slots are not for this pattern, all are recomputed.
    /// Returns false when a contact is outside the pattern (the slots are then invalid).
    pub fn update_slots(
        &mut self,
        dofs: &DofMap,
        pairs: impl Iterator<Item = (usize, usize)>,
    ) -> bool {
        let mut next = std::mem::take(&mut self.slot_scratch.next);
        next.clear();
        next.extend(pairs.map(|(i, j)| [i as u32, j as u32]));
        let old = &self.slot_scratch.pairs;
        let changed = next
            .iter()
            .enumerate()
            .filter(|&(k, p)| old.get(k) != Some(p))
            .count();
        if !self.slot_scratch.valid || 8 * changed > next.len() {
            self.compute_slots(dofs, next.iter().map(|p| (p[0] as usize, p[1] as usize)));
            self.slot_scratch.next = next;
            return true;
        }
        let ww = 4 * dofs.comps * dofs.comps;
        let mut slots = std::mem::take(&mut self.slots);
        slots.resize(next.len() * ww, NONE);
        let mut found = true;
        for (k, p) in next.iter().enumerate() {
            if old.get(k) == Some(p) {
                continue;
            }
            for e in 0..ww {
                match self.search_slot(dofs, (p[0] as usize, p[1] as usize), e) {
                    Some(slot) => slots[k * ww + e] = slot,
                    None => found = false,
                }
            }
        }
        self.slots = slots;
        self.slot_scratch.next = std::mem::replace(&mut self.slot_scratch.pairs, next);
        self.slot_scratch.valid = found;
        found
    }

    /// Adds contact `k`'s block (row-major, `(2 comps)^2` entries, [`super::block`])
    /// between particles `i` and `j`: stored entries into `values`, couplings to prescribed
    /// velocities into `rhs` (`rhs_r -= C_rf v_f`).
    #[inline]
    pub fn add_block(
        &mut self,
        dofs: &DofMap,
        k: usize,
        (i, j): (usize, usize),
        block: &[f64],
        rhs: &mut [f64],
    ) {
        let w = 2 * dofs.comps;
        let ww = w * w;
        for e in 0..ww {
            let slot = self.slots[k * ww + e];
            if slot == NONE {
                continue;
            }
            let v = block[e];
            if slot == COUPLED {
                if let (Dof::Free(r), Dof::Fixed(vf)) = entry(dofs, i, j, e) {
                    rhs[r as usize] -= v * vf;
                }
            } else {
                self.values[slot as usize] += v;
            }
        }
    }

    /// Numeric factorisation of the assembled `values`.
    pub fn factorise(&mut self) -> Result<()> {
        let (Some(sym), Some(chol), Some(mem)) = (
            self.symbolic.as_ref(),
            self.chol.as_ref(),
            self.mem.as_mut(),
        ) else {
            return Err(Error::NotFactorised {
                what: "damping factorisation",
            });
        };
        let a = SparseColMatRef::new(sym.as_ref(), &self.values);
        let t = std::time::Instant::now();
        chol.factorize_numeric_llt(
            &mut self.l_values,
            a,
            Side::Lower,
            LltRegularization::default(),
            Par::Seq,
            MemStack::new(mem),
            Default::default(),
        )
        .map_err(|_| Error::NotPositiveDefinite {
            system: "damping matrix",
        })?;
        self.stats.numeric_s += t.elapsed().as_secs_f64();
        self.stats.numeric += 1;
        self.factor_valid = true;
        Ok(())
    }

    /// Solves with the current factor, in place, for `ncols` column-major right-hand sides.
    pub fn solve_in_place(&mut self, rhs: &mut [f64], ncols: usize) -> Result<()> {
        if rhs.len() != ncols * self.ndof {
            return Err(Error::LengthMismatch {
                what: "right-hand sides",
                got: rhs.len(),
                expected: ncols * self.ndof,
            });
        }
        if !self.factor_valid {
            return Err(Error::NotFactorised {
                what: "damping solve",
            });
        }
        self.reserve_solves(ncols)?;
        let (Some(chol), Some(mem)) = (self.chol.as_ref(), self.mem.as_mut()) else {
            return Err(Error::NotFactorised {
                what: "damping solve",
            });
        };
        let t = std::time::Instant::now();
        let llt = LltRef::new(chol, &self.l_values);
        llt.solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(rhs, self.ndof, ncols),
            Par::Seq,
            MemStack::new(mem),
        );
        self.stats.solve_s += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// Factorises and solves one right-hand side in place.
    pub fn factor_solve(&mut self, rhs: &mut [f64]) -> Result<()> {
        self.factorise()?;
        self.solve_in_place(rhs, 1)
    }

    /// The reused factor and whether it is valid, when factor reuse is on (a checkpoint
    /// saves it: the next solves are preconditioned by it).
    pub fn factor_state(&self) -> Option<(Vec<f64>, bool)> {
        self.reuse_tol
            .map(|_| (self.l_values.clone(), self.factor_valid))
    }
    /// Puts back a factor [`Self::factor_state`] returned, after [`Self::build`] of the
    /// same pattern.
    ///
    /// Errors: a factor of another size than the symbolic analysis's (`Err(())`).
    #[allow(clippy::result_unit_err)]
    pub fn restore_factor(&mut self, l: Vec<f64>, valid: bool) -> std::result::Result<(), ()> {
        if l.len() != self.l_values.len() {
            return Err(());
        }
        self.l_values = l;
        self.factor_valid = valid;
        Ok(())
    }
    /// The iterative solver's starting guess (the last solution).
    pub fn warm(&self) -> &[f64] {
        &self.warm
    }
    /// Sets the iterative solver's starting guess.
    pub fn set_warm(&mut self, warm: Vec<f64>) {
        self.warm = warm;
    }

    /// The assembled lower triangle in compressed columns `(col_ptr, row_idx, values)`,
    /// once a pattern is built.
    pub fn lower(&self) -> Option<(&[usize], &[usize], &[f64])> {
        let sym = self.symbolic.as_ref()?;
        Some((sym.col_ptr(), sym.row_idx(), &self.values))
    }

    /// Solves the assembled system for one right-hand side in place: with factor reuse
    /// enabled and a factor of the same pattern at hand, by conjugate gradients
    /// preconditioned with that (older) factor, falling back to a fresh factorisation when
    /// they do not reach the tolerance within `MAX_CG` iterations; else by a fresh
    /// factorisation.
    pub fn solve(&mut self, rhs: &mut [f64]) -> Result<()> {
        const MAX_CG: usize = 8;
        if let Some((tol, budget)) = self.iterative {
            return self.solve_iterative(rhs, tol, budget);
        }
        let Some(tol) = self.reuse_tol.filter(|_| self.factor_valid) else {
            return self.factor_solve(rhs);
        };
        let t = std::time::Instant::now();
        let nd = self.ndof;
        let (Some(sym), Some(chol), Some(mem)) = (
            self.symbolic.as_ref(),
            self.chol.as_ref(),
            self.mem.as_mut(),
        ) else {
            return self.factor_solve(rhs);
        };
        let (col_ptr, row_idx) = (sym.col_ptr(), sym.row_idx());
        let llt = LltRef::new(chol, &self.l_values);
        let [x, r, z, p, q] = &mut self.cg;
        for v in [&mut *x, &mut *r, &mut *z, &mut *p, &mut *q] {
            v.clear();
            v.resize(nd, 0.0);
        }
        let values = &self.values;
        let matvec =
            |v: &[f64], y: &mut [f64]| super::level::sym_matvec(col_ptr, row_idx, values, v, y);
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        r.copy_from_slice(rhs);
        let bnorm = dot(r, r).sqrt();
        let mut converged = bnorm == 0.0;
        let mut iters = 0;
        if !converged {
            z.copy_from_slice(r);
            llt.solve_in_place_with_conj(
                Conj::No,
                MatMut::from_column_major_slice_mut(z, nd, 1),
                Par::Seq,
                MemStack::new(mem),
            );
            p.copy_from_slice(z);
            let mut rz = dot(r, z);
            for _ in 0..MAX_CG {
                iters += 1;
                matvec(p, q);
                let alpha = rz / dot(p, q);
                for k in 0..nd {
                    x[k] += alpha * p[k];
                    r[k] -= alpha * q[k];
                }
                if dot(r, r).sqrt() <= tol * bnorm {
                    converged = true;
                    break;
                }
                z.copy_from_slice(r);
                llt.solve_in_place_with_conj(
                    Conj::No,
                    MatMut::from_column_major_slice_mut(z, nd, 1),
                    Par::Seq,
                    MemStack::new(mem),
                );
                let rz_new = dot(r, z);
                let beta = rz_new / rz;
                rz = rz_new;
                for k in 0..nd {
                    p[k] = z[k] + beta * p[k];
                }
            }
        }
        self.stats.solve_s += t.elapsed().as_secs_f64();
        self.stats.cg_iterations += iters as u64;
        if converged && x.iter().all(|v| v.is_finite()) {
            rhs.copy_from_slice(x);
            self.stats.reused_factor_solves += 1;
            Ok(())
        } else {
            // The factor is too old for this matrix: `rhs` still holds the right-hand side.
            self.factor_solve(rhs)
        }
    }
}

impl SparseSystem {
    /// Solves the assembled system for one right-hand side in place by conjugate gradients
    /// from the last solution (`super::pcg`), preconditioned by block Jacobi or, with
    /// `multigrid`, by a hierarchy built for the current values (`super::amg`).
    ///
    /// Errors: [`Error::NotConverged`] when `budget` iterations do not reach the relative
    /// residual `tol`; a missing pattern.
    fn solve_iterative(&mut self, rhs: &mut [f64], tol: f64, budget: usize) -> Result<()> {
        let t = std::time::Instant::now();
        let Some(sym) = self.symbolic.as_ref() else {
            return Err(Error::NotFactorised {
                what: "iterative damping solve (no pattern)",
            });
        };
        let nd = self.ndof;
        if rhs.len() != nd {
            return Err(Error::LengthMismatch {
                what: "right-hand side",
                got: rhs.len(),
                expected: nd,
            });
        }
        let mut x = std::mem::take(&mut self.warm);
        if x.len() != nd || !x.iter().all(|v| v.is_finite()) {
            x.clear();
            x.resize(nd, 0.0);
        }
        let _ = sym;
        let Some(op) = self.cg_op.as_mut() else {
            return Err(Error::NotFactorised {
                what: "iterative damping solve (no operator)",
            });
        };
        if !op.refresh(&self.values, self.multigrid) {
            return Err(Error::NotFactorised {
                what: "block-Jacobi preconditioner of the damping matrix (a block is not positive definite)",
            });
        }
        let mg = match self.mg.as_mut() {
            Some(mg) if self.multigrid => {
                let ts = std::time::Instant::now();
                let ok = mg.setup(self.pool.as_deref(), op.view());
                self.stats.multigrid_setup_s += ts.elapsed().as_secs_f64();
                self.stats.multigrid_levels = mg.depth() + 1;
                if !ok {
                    return Err(Error::NotFactorised {
                        what: "multigrid preconditioner of the damping matrix (a coarse level is not positive definite)",
                    });
                }
                Some(mg)
            }
            _ => None,
        };
        let view = op.view();
        self.stats.bytes_per_iteration = view.matrix_bytes()
            + 80 * view.n()
            + match mg.as_deref() {
                Some(m) => m.cycle_bytes(view),
                None => view.inverse_bytes(),
            };
        let outcome = super::pcg::preconditioned_cg(
            op,
            mg,
            self.pool.as_deref(),
            rhs,
            &mut x,
            tol,
            budget,
            &mut self.pcg,
        );
        self.stats.solve_s += t.elapsed().as_secs_f64();
        self.stats.cg_iterations += outcome.iterations as u64;
        self.stats.cg_condition = outcome.condition;
        if let super::pcg::Ending::Breakdown(cause) = outcome.ending {
            return Err(Error::SolverBreakdown {
                what: "conjugate-gradient damping solve",
                iterations: outcome.iterations,
                cause,
            });
        }
        if outcome.ending != super::pcg::Ending::Converged || !x.iter().all(|v| v.is_finite()) {
            // No warm start from a failed solve; the last iterate goes back in `rhs` for
            // the caller's diagnosis (a loaded floppy mechanism, whose solution lies
            // `1 / eps` out along a nearly null mode, is what stops a budget).
            rhs.copy_from_slice(&x);
            return Err(Error::NotConverged {
                what: "conjugate-gradient damping solve",
                iterations: outcome.iterations,
                tolerance: tol,
            });
        }
        rhs.copy_from_slice(&x);
        self.warm = x;
        self.stats.iterative_solves += 1;
        Ok(())
    }
}

/// Groups `items` `(key, value)` by key (`key < keys`), keeping their order within a
/// key: key `k`'s values are `out[start[k]..start[k + 1]]` (a counting sort; `fill` is
/// scratch).
fn bucket(
    keys: usize,
    items: impl Iterator<Item = (usize, u32)> + Clone,
    start: &mut Vec<u32>,
    out: &mut Vec<u32>,
    fill: &mut Vec<u32>,
) {
    start.clear();
    start.resize(keys + 1, 0);
    for (k, _) in items.clone() {
        start[k + 1] += 1;
    }
    for k in 0..keys {
        start[k + 1] += start[k];
    }
    out.clear();
    out.resize(start[keys] as usize, 0);
    fill.clear();
    fill.extend_from_slice(&start[..keys]);
    for (k, v) in items {
        out[fill[k] as usize] = v;
        fill[k] += 1;
    }
}

/// The multigrid's level-0 description: per unknown of the operator's numbering (`fwd[new]
/// = old`), a particle's translation component (with its position relative to the
/// particles' centroid), its spin component, or a shared platen unknown.
fn dof_kinds<V: Vector>(dofs: &DofMap, x: &[V], fwd: &[u32]) -> Vec<super::amg::DofKind> {
    use super::amg::DofKind;
    let n = x.len().max(1);
    let mut centroid = [0.0; 3];
    for p in x {
        for (c, e) in centroid.iter_mut().enumerate().take(dofs.dim) {
            *e += p.get(c) / n as f64;
        }
    }
    let mut kind = vec![DofKind::Shared; dofs.ndof];
    for (p, xp) in x.iter().enumerate() {
        for c in 0..dofs.comps {
            if let Dof::Free(d) = dofs.get(p, c) {
                let d = d as usize;
                if dofs.share[d] != 1 {
                    continue;
                }
                kind[d] = if c < dofs.dim {
                    let mut rel = [0.0; 3];
                    for (k, e) in rel.iter_mut().enumerate().take(dofs.dim) {
                        *e = xp.get(k) - centroid[k];
                    }
                    DofKind::Translation { c: c as u8, x: rel }
                } else {
                    DofKind::Spin {
                        c: (c - dofs.dim) as u8,
                    }
                };
            }
        }
    }
    fwd.iter().map(|&d| kind[d as usize]).collect()
}

/// Dof elimination order from the geometric nested dissection of the particles: each
/// particle's own unknowns in component order, the unknowns several particles share (rigid
/// platens) last.
fn dof_ordering<V: Vector>(
    dofs: &DofMap,
    pairs: &[(u32, u32)],
    x: &[V],
) -> (Vec<usize>, Vec<usize>) {
    let n = x.len();
    let mut start = vec![0usize; n + 1];
    for &(i, j) in pairs {
        start[i as usize + 1] += 1;
        start[j as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut nbr = vec![0u32; start[n]];
    for &(i, j) in pairs {
        nbr[fill[i as usize]] = j;
        fill[i as usize] += 1;
        nbr[fill[j as usize]] = i;
        fill[j as usize] += 1;
    }
    let order = super::ordering::nested_dissection(x, &start, &nbr);
    let nd = dofs.ndof;
    let mut fwd = Vec::with_capacity(nd);
    let mut seen = vec![false; nd];
    for &p in &order {
        for c in 0..dofs.comps {
            if let Dof::Free(d) = dofs.get(p as usize, c) {
                if dofs.share[d as usize] == 1 {
                    fwd.push(d as usize);
                    seen[d as usize] = true;
                }
            }
        }
    }
    // Shared platen unknowns couple to a whole row of particles: eliminate them last.
    fwd.extend((0..nd).filter(|&d| !seen[d]));
    let mut inv = vec![0usize; nd];
    for (k, &d) in fwd.iter().enumerate() {
        inv[d] = k;
    }
    (fwd, inv)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;

    /// Seven disks with spins: particle 0's y prescribed, particles 4 and 5 sharing their
    /// x (a platen), particle 3's spin prescribed, particle 6 without pairs (only its
    /// diagonal is in the pattern); the system built over its pairs.
    fn seven_disks() -> (DofMap, SparseSystem) {
        let mut dofs = DofMap {
            comps: 3,
            dim: 2,
            ..Default::default()
        };
        let mut next = 0u32;
        let mut free = || {
            next += 1;
            Dof::Free(next - 1)
        };
        for i in 0..7 {
            for p in 0..3 {
                let d = match (i, p) {
                    (0, 1) | (3, 2) => Dof::Fixed(0.5),
                    (5, 0) => Dof::Free(u32::MAX),
                    _ => free(),
                };
                dofs.dof.push(d);
            }
        }
        let shared = dofs.dof[4 * 3];
        dofs.dof[5 * 3] = shared;
        dofs.ndof = next as usize;
        dofs.finish(&[1.0; 7], Some(&[0.1; 7]));
        let pairs: Vec<(u32, u32)> = vec![(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (0, 5), (1, 4)];
        let x: Vec<DVec2> = (0..7)
            .map(|i| DVec2::new(i as f64, (i % 2) as f64))
            .collect();
        let mut sys = SparseSystem::default();
        sys.build(&dofs, &pairs, OrderingPolicy::Amd, &x).unwrap();
        (dofs, sys)
    }

    /// The slots found by scattering columns are those of a binary search for every
    /// entry, with prescribed, shared and spin components.
    #[test]
    fn slots_equal_a_search_per_entry() {
        let (dofs, mut sys) = seven_disks();
        let contacts = [(1, 0), (2, 1), (3, 2), (4, 3), (5, 4), (0, 5), (4, 1)];
        sys.compute_slots(&dofs, contacts.iter().copied());
        let sym = sys.symbolic.as_ref().unwrap();
        let (col_ptr, row_idx) = (sym.col_ptr(), sym.row_idx());
        let mut expected = vec![];
        for &(i, j) in &contacts {
            for e in 0..36 {
                expected.push(match entry(&dofs, i, j, e) {
                    (Dof::Free(r), Dof::Free(col)) if r >= col => {
                        let (s, t) = (col_ptr[col as usize], col_ptr[col as usize + 1]);
                        (s + row_idx[s..t].binary_search(&(r as usize)).unwrap()) as u32
                    }
                    (Dof::Free(_), Dof::Fixed(_)) => COUPLED,
                    _ => NONE,
                });
            }
        }
        assert_eq!(sys.slots, expected);
        assert!(sys.slots.contains(&COUPLED) && sys.slots.contains(&NONE));
    }

    /// Updating the slots after contacts formed and broke gives the slots computed afresh,
    /// by the per-contact search for a few changes and by the full computation for many;
    /// a contact outside the pattern is reported.
    #[test]
    fn updated_slots_equal_fresh_ones() {
        let (dofs, mut sys) = seven_disks();
        let fresh = |contacts: &[(usize, usize)]| {
            let (dofs, mut s) = seven_disks();
            s.compute_slots(&dofs, contacts.iter().copied());
            s.slots
        };
        let mut contacts = vec![
            (1, 0),
            (2, 1),
            (3, 2),
            (4, 3),
            (5, 4),
            (0, 5),
            (4, 1),
            (2, 1),
            (3, 2),
        ];
        contacts.extend([(0, 1); 8]);
        sys.compute_slots(&dofs, contacts.iter().copied());
        // One contact breaks (the last swapped into its place), one forms: 2 of 17 changed.
        contacts.swap_remove(2);
        contacts.push((1, 4));
        assert!(sys.update_slots(&dofs, contacts.iter().copied()));
        assert_eq!(sys.slots, fresh(&contacts));
        // Many change (more than an eighth): the full computation.
        contacts.reverse();
        contacts.truncate(12);
        assert!(sys.update_slots(&dofs, contacts.iter().copied()));
        assert_eq!(sys.slots, fresh(&contacts));
        // Nothing changed.
        assert!(sys.update_slots(&dofs, contacts.iter().copied()));
        assert_eq!(sys.slots, fresh(&contacts));
        // A pair the pattern does not hold: reported, and the slots no longer trusted.
        contacts[0] = (2, 5);
        assert!(!sys.update_slots(&dofs, contacts.iter().copied()));
        assert!(!sys.slot_scratch.valid);
    }
}
