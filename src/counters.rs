//! Work counters: how often each optional stage of the step pipeline ran. They make
//! "a scene pays only for the effects it declares" testable.

/// Number of times each stage ran since the simulation was built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Counters {
    /// Steps taken.
    pub steps: u64,
    /// Whole-assembly `psi` estimates (Fourier fits).
    pub psi_estimates: u64,
    /// `gamma` (specimen area) estimates.
    pub gamma_estimates: u64,
    /// Contact-geometry passes (stage 1: normals and lengths stored in the contact list);
    /// skipped on a step when only an integrator that computes the normals itself reads
    /// them (the explicit step with a constant law and no break rule).
    pub geometry_updates: u64,
    /// Steps on which the external-force array was assembled (only scenes whose loadings
    /// add forces, such as a uniaxial stress or gravity, have one).
    pub external_force_assemblies: u64,
    /// Steps on which new contacts were looked for.
    pub contact_formation_checks: u64,
    /// Neighbour candidate lists built (cell-list searches).
    pub neighbour_searches: u64,
    /// Steps on which contacts were checked for breaking.
    pub break_checks: u64,
    /// Contact-law batch evaluations.
    pub law_evaluations: u64,
    /// External-load evaluations.
    pub load_evaluations: u64,
    /// Stress / observer evaluations.
    pub stress_evaluations: u64,
    /// Contacts formed.
    pub contacts_formed: u64,
    /// Contacts broken.
    pub contacts_broken: u64,
    /// Steps the integrator shortened so that no particle moved more than its
    /// displacement bound ([`crate::integrate::InertiaFree::with_displacement_bound`]).
    pub displacement_limited_steps: u64,
}

impl Counters {
    /// The counters in their field order (a checkpoint's record of them).
    pub(crate) fn to_array(self) -> [u64; 14] {
        [
            self.steps,
            self.psi_estimates,
            self.gamma_estimates,
            self.geometry_updates,
            self.external_force_assemblies,
            self.contact_formation_checks,
            self.neighbour_searches,
            self.break_checks,
            self.law_evaluations,
            self.load_evaluations,
            self.stress_evaluations,
            self.contacts_formed,
            self.contacts_broken,
            self.displacement_limited_steps,
        ]
    }

    /// [`Counters::to_array`] read back.
    pub(crate) fn from_array(c: [u64; 14]) -> Self {
        Self {
            steps: c[0],
            psi_estimates: c[1],
            gamma_estimates: c[2],
            geometry_updates: c[3],
            external_force_assemblies: c[4],
            contact_formation_checks: c[5],
            neighbour_searches: c[6],
            break_checks: c[7],
            law_evaluations: c[8],
            load_evaluations: c[9],
            stress_evaluations: c[10],
            contacts_formed: c[11],
            contacts_broken: c[12],
            displacement_limited_steps: c[13],
        }
    }
}
