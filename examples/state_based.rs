//! The second remedy candidate of docs/measured-response.md, run: a state-based law. Eq. 9
//! scaled per assembly by `1 / R(Z)`, where `R(Z)` is the relaxed / affine ratio of the
//! uniaxial response of periodic cells as a function of their coordination `Z`,
//! calibrated once on cells and then applied to the bounded specimen.
//!
//! The map is built first, from periodic cells of a fresh seed (7) with the paper
//! specimen's parameters, under uniaxial stress in tension and in compression to 30 %
//! (inertia-free, contacts forming on touch): every 1 % the pair (`Z`, relaxed response
//! over affine response) is recorded, and `R(Z)` is the piecewise-linear interpolation of
//! the pairs of both modes sorted by `Z` (pairs with equal `Z` averaged). The law reads
//! the coordination of the specimen's interior (the particles more than one mean diameter
//! from a face, as the relaxed law's layer), never the test's platen forces or speeds.
//!
//! `cargo run --release --example state_based [-- seed n]` (the paper specimen: seed 1).
use std::sync::{Arc, Mutex};
use viscodem::contact::{
    AssemblyState, ContactGeometry, ContactLaw, ContactRule, Corrected, Needs,
};
use viscodem::experiment::{run_uniaxial_custom, IntegratorChoice, LawChoice, UniaxialCase};
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::measure::surface_layer;
use viscodem::periodic::{MacroControl, PeriodicSimulation};
use viscodem::scene::periodic_packing;
use viscodem::scene::{disordered_packing, PackingParams};

/// Eq. 9 divided by the cells' relaxation ratio at the interior's coordination.
#[derive(Debug)]
struct StateScaled {
    base: Corrected,
    map: Vec<(f64, f64)>,
    last: Arc<Mutex<(f64, f64)>>,
}

impl StateScaled {
    fn ratio(&self, z: f64) -> f64 {
        let m = &self.map;
        if z <= m[0].0 {
            return m[0].1;
        }
        for w in m.windows(2) {
            if z <= w[1].0 {
                let t = (z - w[0].0) / (w[1].0 - w[0].0);
                return w[0].1 + t * (w[1].1 - w[0].1);
            }
        }
        m[m.len() - 1].1
    }
}

impl ContactLaw for StateScaled {
    fn name(&self) -> &'static str {
        "state-based"
    }
    fn needs(&self) -> Needs {
        ContactLaw::<viscodem::D2>::needs(&self.base)
    }
    fn dashpots(
        &self,
        g: ContactGeometry<'_>,
        state: &AssemblyState,
        eta_hat: &mut [f64],
    ) -> viscodem::Result<()> {
        self.base.dashpots(g, state, eta_hat)?;
        let d = 2.0 * g.radii.iter().sum::<f64>() / g.radii.len() as f64;
        let surface = surface_layer::<viscodem::D2>(g.positions, g.radii, d);
        let mut bonds = vec![0u32; g.positions.len()];
        for (&i, &j) in g.first.iter().zip(g.second) {
            bonds[i as usize] += 1;
            bonds[j as usize] += 1;
        }
        let (mut sum, mut count) = (0.0, 0.0);
        for (k, &b) in bonds.iter().enumerate() {
            if !surface[k] {
                sum += b as f64;
                count += 1.0;
            }
        }
        let z = sum / count;
        let r = self.ratio(z);
        *self.last.lock().unwrap() = (z, r);
        eta_hat.iter_mut().for_each(|e| *e /= r);
        Ok(())
    }
}

fn main() -> viscodem::Result<()> {
    let arg = |k: usize| std::env::args().nth(k);
    let target = 16.0 / 15.0;
    // 1. The map, from cells of a fresh seed.
    let cell = periodic_packing(&PackingParams {
        seed: 7,
        ..PackingParams::default()
    })?;
    let mut pairs: Vec<(f64, f64)> = vec![];
    for tension in [true, false] {
        let s = if tension { 1e-4 } else { -1e-4 };
        let mut sim = PeriodicSimulation::builder(cell.clone())
            .law_boxed(LawChoice::Corrected.build(1.0)?)
            .control(MacroControl::uniaxial_stress(s))
            .integrator(InertiaFree::new(StepControl::Strain(1e-3))?)
            .rule(ContactRule::default())
            .build_periodic()?;
        let mut next = 0.01;
        while sim.strain_yy().abs() < 0.30 + 1e-9 {
            let st = sim.step()?;
            if sim.strain_yy().abs() >= next - 1e-9 {
                next += 0.01;
                let t = st
                    .tensors
                    .as_ref()
                    .expect("inertia-free steps give the tensors");
                let relaxed = t.relaxed.uniaxial(1)?.viscosity;
                let affine = t.affine.uniaxial(1)?.viscosity;
                pairs.push((sim.assembly().coordination(), relaxed / affine));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut map: Vec<(f64, f64)> = vec![];
    for (z, r) in pairs {
        match map.last_mut() {
            Some(last) if (last.0 - z).abs() < 1e-9 => last.1 = 0.5 * (last.1 + r),
            _ => map.push((z, r)),
        }
    }
    println!(
        "map R(Z) from {} cell states (seed 7): Z {:.2}-{:.2}, R {:.3}-{:.3}",
        map.len(),
        map[0].0,
        map[map.len() - 1].0,
        map.iter().map(|p| p.1).fold(f64::INFINITY, f64::min),
        map.iter().map(|p| p.1).fold(0.0, f64::max)
    );
    // 2. The bounded specimen.
    let params = PackingParams {
        seed: arg(1).map_or(1, |s| s.parse().expect("seed")),
        n: arg(2).map_or(1056, |s| s.parse().expect("n")),
        ..PackingParams::default()
    };
    let spec = disordered_packing(&params)?;
    println!(
        "\n| mode | strain | eta_meas / (16/15 eta) | interior Z | R(Z) |\n|---|---:|---:|---:|---:|"
    );
    for tension in [true, false] {
        let case = UniaxialCase::paper(LawChoice::Corrected, tension);
        let last = Arc::new(Mutex::new((0.0, 0.0)));
        let law = StateScaled {
            base: Corrected::new(1.0)?,
            map: map.clone(),
            last: last.clone(),
        };
        let mut next = 0.05;
        run_uniaxial_custom(
            &spec,
            &case,
            Box::new(law),
            IntegratorChoice::InertiaFree(1e-3).build()?,
            |_, p| {
                if p.strain.abs() >= next - 1e-9 {
                    next += 0.05;
                    let (z, r) = *last.lock().unwrap();
                    println!(
                        "| {} | {:+.2} | {:.3} | {z:.2} | {r:.3} |",
                        case.mode(),
                        p.strain,
                        p.eta_meas / target
                    );
                }
            },
        )?;
    }
    Ok(())
}
