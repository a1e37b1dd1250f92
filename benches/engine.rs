//! Engine benchmarks: explicit step against N, contact geometry and neighbour search,
//! psi/gamma estimate, law evaluation raw vs corrected, implicit steps against N, the 3D
//! iterative solvers at two sizes.
//! `cargo bench --bench engine` (under `cargo test` each runs once, as a smoke test).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use glam::DVec2;
use std::hint::black_box;
use viscodem::contact::{AssemblyState, ContactLaw, ContactList, ContactRule, Corrected, Raw};
use viscodem::fabric::FourierPsi;
use viscodem::integrate::{Explicit, InertiaFree, StepControl};
use viscodem::loading::GroupForce;
use viscodem::measure::Extent;
use viscodem::scene::{peer_lattice, Specimen};
use viscodem::{Group, ParticleStorage, Particles, Simulation};

fn lattice(n: usize) -> Specimen {
    peer_lattice(n).unwrap()
}

fn peer_sim(spec: &Specimen, threads: usize) -> Simulation<Particles> {
    Simulation::builder(spec.particles.clone())
        .contacts(spec.bonds.clone())
        .rule(ContactRule::bonded())
        .law(Raw::constant(1.0).unwrap())
        .integrator(Explicit::fixed(0.01).unwrap())
        .loading(GroupForce::new(Group::Top, DVec2::new(0.0, 5e-7)).unwrap())
        .loading(GroupForce::new(Group::Bottom, DVec2::new(0.0, -5e-7)).unwrap())
        .threads(threads)
        .build()
        .unwrap()
}

fn explicit_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("explicit_step");
    for n in [1056usize, 10_000, 99_856, 1_000_000] {
        let spec = lattice(n);
        if n >= 99_856 {
            g.sample_size(10);
        }
        g.throughput(Throughput::Elements(n as u64));
        for threads in [1usize, 2] {
            let mut sim = peer_sim(&spec, threads);
            g.bench_with_input(
                BenchmarkId::new(format!("threads{threads}"), n),
                &n,
                |b, _| b.iter(|| sim.step().unwrap()),
            );
        }
    }
    g.finish();
}

fn contacts(c: &mut Criterion) {
    let spec = lattice(99_856);
    let p = &spec.particles;
    let mut g = c.benchmark_group("contacts_99856");
    g.sample_size(20);
    g.throughput(Throughput::Elements(spec.bonds.len() as u64));
    let mut list = spec.bonds.clone();
    g.bench_function("geometry_update", |b| {
        b.iter(|| list.update_geometry(black_box(p.positions())).unwrap())
    });
    g.throughput(Throughput::Elements(p.len() as u64));
    g.bench_function("cell_list_search", |b| {
        b.iter(|| ContactList::detect(black_box(p.positions()), p.radii()).unwrap())
    });
    g.finish();
}

fn fabric_and_laws(c: &mut Criterion) {
    let spec = lattice(99_856);
    let p = &spec.particles;
    let mut list = spec.bonds.clone();
    list.update_geometry(p.positions()).unwrap();
    let nc = list.len();
    let z = 2.0 * nc as f64 / p.len() as f64;
    let mut g = c.benchmark_group("state_and_law");
    g.sample_size(20);
    g.throughput(Throughput::Elements(nc as u64));
    g.bench_function("psi_fit_order2", |b| {
        b.iter(|| FourierPsi::fit_unit_normals(black_box(list.normals()), 2, z).unwrap())
    });
    g.throughput(Throughput::Elements(p.len() as u64));
    g.bench_function("gamma_envelope", |b| {
        b.iter(|| Extent::of(black_box(p.positions()), p.radii()).area())
    });
    g.throughput(Throughput::Elements(nc as u64));
    let state = AssemblyState {
        psi: Some(FourierPsi::fit_unit_normals(list.normals(), 2, z).unwrap()),
        gamma: Some(p.masses().iter().sum::<f64>() / Extent::of(p.positions(), p.radii()).area()),
        mean_mass: 1.0,
        particles: p.len(),
        periods: [None; 3],
    };
    let raw = Raw::constant(1.0).unwrap();
    let corrected = Corrected::new(1.0).unwrap();
    for (name, law) in [
        ("raw", &raw as &dyn ContactLaw),
        ("corrected", &corrected as &dyn ContactLaw),
    ] {
        g.bench_function(format!("law_{name}"), |b| {
            b.iter(|| {
                let (geo, eta) = list.split_for_law(p.positions(), p.radii(), p.masses());
                law.dashpots(geo, &state, eta).unwrap();
            })
        });
    }
    g.finish();
}

fn implicit_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("inertia_free_step");
    g.sample_size(10);
    for n in [10_000usize, 99_856] {
        let spec = lattice(n);
        let mut sim = Simulation::builder(spec.particles.clone())
            .contacts(spec.bonds.clone())
            .rule(ContactRule::bonded())
            .law(Raw::constant(1.0).unwrap())
            // The lattice's loaded rows drive a mechanism (89 % of the power into the
            // regularisation drag): timing only, the floppy check is off.
            .integrator(
                InertiaFree::new(StepControl::Time(1.0))
                    .unwrap()
                    .with_floppy_tolerance(1.0)
                    .unwrap(),
            )
            .loading(GroupForce::new(Group::Top, DVec2::new(0.0, 5e-7)).unwrap())
            .loading(GroupForce::new(Group::Bottom, DVec2::new(0.0, -5e-7)).unwrap())
            .build()
            .unwrap();
        sim.step().unwrap(); // symbolic analysis outside the timing
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| sim.step().unwrap())
        });
    }
    g.finish();
}

/// The iterative solvers of the 3D inertia-free step at two sizes: disordered sphere
/// packings (`phi = 0.66`, as `perf_implicit -- 3d` builds them) in compression between
/// rigid platens, strain steps of `5e-3`, raw law, to the relative residual `1e-8`, by
/// block-Jacobi and by multigrid-preconditioned conjugate gradients, each step warm-started
/// from the last (docs/performance.md, "An outside anchor", has the iteration counts).
fn implicit_solver_3d(c: &mut Criterion) {
    use viscodem::experiment::LawChoice;
    use viscodem::loading::{Transmission, UniaxialStress};
    use viscodem::scene::{sphere_packing, PackingParams};
    let mut g = c.benchmark_group("inertia_free_step_3d");
    g.sample_size(10);
    for n in [4_000usize, 30_000] {
        let spec = sphere_packing(&PackingParams {
            n,
            phi: 0.66,
            stages: 10,
            sweeps: 100,
            ..PackingParams::default()
        })
        .unwrap();
        for (name, multigrid) in [("block_jacobi_cg", false), ("multigrid_cg", true)] {
            let integ = InertiaFree::new(StepControl::Strain(5e-3)).unwrap();
            let integ = if multigrid {
                integ.with_multigrid_solver(1e-8, 100_000)
            } else {
                integ.with_iterative_solver(1e-8, 100_000)
            }
            .unwrap();
            let mut sim = Simulation::builder(spec.particles.clone())
                .rule(ContactRule::default())
                .contacts(spec.bonds.clone())
                .law_boxed(LawChoice::Raw.build_in(1.0).unwrap())
                .integrator(integ)
                .loading(UniaxialStress::new(-1e-4, Transmission::Platens).unwrap())
                .build()
                .unwrap();
            sim.step().unwrap(); // the pattern outside the timing
            g.throughput(Throughput::Elements(n as u64));
            g.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| sim.step().unwrap())
            });
        }
    }
    g.finish();
}

criterion_group!(
    benches,
    explicit_step,
    contacts,
    fabric_and_laws,
    implicit_step,
    implicit_solver_3d
);
criterion_main!(benches);
