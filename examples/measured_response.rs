//! Diagnosis of the measured response of the paper specimen (docs/measured-response.md):
//! at every 5 % of strain of the paper's tension and compression runs, the measured
//! `eta_meas`, the affine response of the current contacts, the relaxed response of the
//! interior with the surface layer held at the affine velocity (layers of 2 and 4 mean
//! diameters), and what changes in the packing: `Z`, the share of contacts being
//! stretched, the spread of `eta_hat` and of `(touch / r)^2`, the fabric harmonics of
//! orders 2, 4, 6, the median local non-affine displacement `D2min` since the start
//! (Falk and Langer, over each particle's contacts, per `d^2`) and the aspect ratio; then
//! the periodic cell of the same packing parameters under the same stress and law.
//! Specimen seeds and sizes: `-- corrected <seed> <n> <bond_gap>`.
//!
//! `cargo run --release --example measured_response [-- corrected | exact | raw]`
use glam::DVec2;
use viscodem::contact::ContactRule;
use viscodem::experiment::{run_uniaxial, LawChoice, UniaxialCase};
use viscodem::integrate::{InertiaFree, StepControl};
use viscodem::measure::{surface_layer, Extent};
use viscodem::periodic::{homogenise_kinematic, DampingSystem, MacroControl, PeriodicSimulation};
use viscodem::scene::periodic_packing;
use viscodem::scene::{disordered_packing, PackingParams};
use viscodem::{ParticleStorage, D2};

/// `|<exp(i k theta)>|` of the contact normals for `k = 2, 4, 6`.
fn harmonics(normals: &[DVec2]) -> [f64; 3] {
    [2.0, 4.0, 6.0].map(|k| {
        let (c, s) = normals.iter().fold((0.0, 0.0), |(c, s), n| {
            let t = k * n.y.atan2(n.x);
            (c + t.cos(), s + t.sin())
        });
        c.hypot(s) / normals.len() as f64
    })
}

/// Median over the particles of `D2min / d^2`: the residual of the best local affine map
/// of each particle's contact branches from the reference positions `x0` to `x`.
fn d2min_median(x: &[DVec2], x0: &[DVec2], first: &[u32], second: &[u32], d: f64) -> f64 {
    let n = x.len();
    let mut xy = vec![[0.0f64; 4]; n];
    let mut yy = vec![[0.0f64; 4]; n];
    let mut pairs: Vec<Vec<(DVec2, DVec2)>> = vec![vec![]; n];
    for (&i, &j) in first.iter().zip(second) {
        let (i, j) = (i as usize, j as usize);
        let (b, b0) = (x[j] - x[i], x0[j] - x0[i]);
        for (p, s) in [(i, 1.0), (j, -1.0)] {
            let (b, b0) = (b * s, b0 * s);
            xy[p] = [
                xy[p][0] + b.x * b0.x,
                xy[p][1] + b.x * b0.y,
                xy[p][2] + b.y * b0.x,
                xy[p][3] + b.y * b0.y,
            ];
            yy[p] = [
                yy[p][0] + b0.x * b0.x,
                yy[p][1] + b0.x * b0.y,
                yy[p][2] + b0.y * b0.x,
                yy[p][3] + b0.y * b0.y,
            ];
            pairs[p].push((b, b0));
        }
    }
    let mut v: Vec<f64> = (0..n)
        .filter(|&p| pairs[p].len() >= 2)
        .filter_map(|p| {
            let y = yy[p];
            let det = y[0] * y[3] - y[1] * y[2];
            if det.abs() < 1e-12 {
                return None;
            }
            let inv = [y[3] / det, -y[1] / det, -y[2] / det, y[0] / det];
            let m = xy[p];
            let j = [
                m[0] * inv[0] + m[1] * inv[2],
                m[0] * inv[1] + m[1] * inv[3],
                m[2] * inv[0] + m[3] * inv[2],
                m[2] * inv[1] + m[3] * inv[3],
            ];
            let r: f64 = pairs[p]
                .iter()
                .map(|(b, b0)| {
                    let f = DVec2::new(j[0] * b0.x + j[1] * b0.y, j[2] * b0.x + j[3] * b0.y);
                    (*b - f).length_squared()
                })
                .sum();
            Some(r / (pairs[p].len() as f64 * d * d))
        })
        .collect();
    quantile(&mut v, 0.5)
}

/// The `q` quantile of `v` (sorted in place).
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() -> viscodem::Result<()> {
    let law = match std::env::args().nth(1).as_deref() {
        None | Some("corrected") => LawChoice::Corrected,
        Some("exact") => LawChoice::Exact,
        Some("raw") => LawChoice::Raw,
        Some(l) if l.starts_with("tangential") => LawChoice::RelaxedTangential {
            layer: l["tangential".len()..].parse().unwrap_or(1.0),
            every: 10,
            beta0: 0.2,
        },
        Some(l) if l.starts_with("relaxed") => LawChoice::Relaxed {
            layer: l["relaxed".len()..].parse().unwrap_or(2.0),
            every: 10,
        },
        Some(other) => {
            eprintln!("unknown law {other:?}: use corrected, exact or raw");
            std::process::exit(2);
        }
    };
    let arg = |k: usize| std::env::args().nth(k);
    let params = PackingParams {
        seed: arg(2).map_or(1, |s| s.parse().expect("seed")),
        n: arg(3).map_or(1056, |s| s.parse().expect("n")),
        bond_gap: arg(4).map_or(0.05, |s| s.parse().expect("bond gap")),
        ..PackingParams::default()
    };
    let spec = disordered_packing(&params)?;
    let rep = spec.report()?;
    println!(
        "specimen: seed {}, N = {}, bond gap {}, phi = {:.3}, Z = {:.3}",
        params.seed, rep.n, params.bond_gap, rep.phi, rep.z
    );
    let target = 16.0 / 15.0;
    println!(
        "law {}: eta = 1, eta_meas / (16/15 eta), affine, kinematic interior (2 d, 4 d layers)\n",
        law.name()
    );
    println!(
        "| mode | strain | eta_meas | lateral | affine | interior 2d | interior 4d | meas / interior 4d | Z | stretched | eta_hat p10-p90 / mean | (touch/r)^2 p10-p90 | harmonics 2, 4, 6 | D2min / d^2 | h / w |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let x0 = spec.particles.positions().to_vec();
    for tension in [true, false] {
        let case = UniaxialCase::paper(law, tension);
        let mut sys = DampingSystem::default();
        let mut err = Ok(());
        let mut next = 0.05;
        run_uniaxial(&spec, &case, |sim, p| {
            if p.strain.abs() < next - 1e-9 || err.is_err() {
                return;
            }
            next += 0.05;
            let parts = sim.particles();
            let (x, r, m) = (parts.positions(), parts.radii(), parts.masses());
            let c = sim.contacts();
            let d = 2.0 * r.iter().sum::<f64>() / r.len() as f64;
            let area = Extent::<D2>::of(x, r).area();
            let mut interior = |layer: f64| -> viscodem::Result<f64> {
                let held = surface_layer::<D2>(x, r, layer * d);
                let h = homogenise_kinematic(
                    &mut sys,
                    x,
                    r,
                    m,
                    c,
                    c.eta_hat(),
                    sim.tangential_ratio(),
                    &held,
                    area,
                )?;
                Ok(h.relaxed.uniaxial(1)?.viscosity)
            };
            let (i2, i4) = match (interior(2.0), interior(4.0)) {
                (Ok(a), Ok(b)) => (a, b),
                (Err(e), _) | (_, Err(e)) => {
                    err = Err(e);
                    return;
                }
            };
            let v = parts.velocities();
            let stretched = (0..c.len())
                .filter(|&k| {
                    let (i, j) = (c.first()[k] as usize, c.second()[k] as usize);
                    (v[j] - v[i]).dot(c.normals()[k]) > 0.0
                })
                .count() as f64
                / c.len() as f64;
            let mean = c.eta_hat().iter().sum::<f64>() / c.len() as f64;
            let mut e: Vec<f64> = c.eta_hat().iter().map(|v| v / mean).collect();
            let (e10, e90) = (quantile(&mut e, 0.1), quantile(&mut e, 0.9));
            let mut t: Vec<f64> = (0..c.len())
                .map(|k| (c.touching()[k] / c.lengths()[k]).powi(2))
                .collect();
            let (t10, t90) = (quantile(&mut t, 0.1), quantile(&mut t, 0.9));
            let hk = harmonics(c.normals());
            let d2 = d2min_median(x, &x0, c.first(), c.second(), d);
            let ext = Extent::<D2>::of(x, r);
            println!(
                "| {} | {:+.2} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {:.2}-{:.2} | {:.2}-{:.2} | {:.3}, {:.3}, {:.3} | {:.1e} | {:.2} |",
                case.mode(),
                p.strain,
                p.eta_meas / target,
                p.lateral_ratio,
                p.eta_affine / target,
                i2 / target,
                i4 / target,
                p.eta_meas / i4,
                p.coordination,
                stretched,
                e10,
                e90,
                t10,
                t90,
                hk[0],
                hk[1],
                hk[2],
                d2,
                ext.height() / ext.width()
            );
        })?;
        err?;
    }
    // The periodic cell of the same packing parameters (no free surface): the relaxed
    // response under the same stress and law, contacts forming on touch as in the test.
    let cell = periodic_packing(&params)?;
    println!(
        "\nperiodic cell: N = {}, phi = {:.3}, Z = {:.3}\n",
        cell.len(),
        cell.packing_fraction(),
        cell.coordination()
    );
    println!("| mode | strain | relaxed | affine | Z |\n|---|---:|---:|---:|---:|");
    for tension in [true, false] {
        let s = if tension { 1e-4 } else { -1e-4 };
        let mut sim = PeriodicSimulation::builder(cell.clone())
            .law_boxed(law.build(1.0)?)
            .control(MacroControl::uniaxial_stress(s))
            .integrator(InertiaFree::new(StepControl::Strain(1e-3))?)
            .rule(ContactRule::default())
            .build_periodic()?;
        let mut next = 0.05;
        while sim.strain_yy().abs() < 0.30 + 1e-9 {
            let st = sim.step()?;
            if sim.strain_yy().abs() >= next - 1e-9 {
                next += 0.05;
                let t = st
                    .tensors
                    .as_ref()
                    .expect("inertia-free steps give the tensors");
                println!(
                    "| {} | {:+.2} | {:.3} | {:.3} | {:.2} |",
                    if tension { "tension" } else { "compression" },
                    sim.strain_yy(),
                    st.eta_meas() / target,
                    t.affine.uniaxial(1)?.viscosity / target,
                    sim.assembly().coordination()
                );
            }
        }
    }
    Ok(())
}
