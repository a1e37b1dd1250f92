//! Cost of the foundation: psi fit, eq. 4 analytic, Love-Weber sum.
//! `cargo bench --bench tensor`

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;
use viscodem::fabric::{
    eq4_analytic, love_weber, ContactSample, DashpotRule, FourierPsi, PackingState, PsiPolicy,
};
use viscodem::D2;

fn angles(n: usize) -> Vec<f64> {
    // Deterministic pseudo-random angles (golden-ratio sequence).
    (0..n)
        .map(|i| (i as f64 * 0.618_033_988_75).fract() * std::f64::consts::PI)
        .collect()
}

fn bench(c: &mut Criterion) {
    let n = 3000;
    let a = angles(n);
    let mut g = c.benchmark_group("fabric");
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("psi_fit_order2_3000", |b| {
        b.iter(|| FourierPsi::fit(black_box(&a), None, 2, 5.5).unwrap())
    });
    let contacts: Vec<ContactSample<D2>> = a
        .iter()
        .map(|&t| ContactSample {
            normal: glam::DVec2::from_angle(t),
            length: 0.98,
            eta_hat: 1.0,
        })
        .collect();
    g.bench_function("love_weber_3000", |b| {
        b.iter(|| love_weber(black_box(&contacts), 1000.0).unwrap())
    });
    g.finish();
    let psi = FourierPsi::new(5.4, vec![0.3, 0.1], vec![0.05, 0.0]).unwrap();
    let s = PackingState {
        gamma: 0.9,
        a: 0.5,
        rho: 1.0,
        r: 0.98,
    };
    c.bench_function("eq4_analytic_eq9", |b| {
        b.iter(|| {
            eq4_analytic::<D2, _>(
                black_box(&psi),
                PsiPolicy::Error,
                &s,
                DashpotRule::Eq9 { eta: 1.0 },
            )
            .unwrap()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
