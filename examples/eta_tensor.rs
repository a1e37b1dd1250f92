//! The correction in one screen: for an anisotropic contact density, eq. 4 with the raw
//! dashpot is anisotropic; with the eq. 9 dashpot it is eq. 7 (= eq. 8, nu = 1/4), and its
//! 2D uniaxial response is 16/15 eta.
//!
//! `cargo run --release --example eta_tensor`

use viscodem::fabric::{
    dashpot_eq9, eq4_analytic, DashpotRule, FourierPsi, PackingState, PsiPolicy,
};
use viscodem::{Tensor4, D2};

fn print(name: &str, t: &Tensor4<D2>) -> viscodem::Result<()> {
    let v = t.voigt().m;
    let u = t.uniaxial(1)?;
    println!("{name}");
    for row in v.iter().take(3) {
        println!("    [{:9.5} {:9.5} {:9.5}]", row[0], row[1], row[2]);
    }
    println!(
        "    anisotropy {:.2e}   uniaxial (y): eta_meas = {:.6}, lateral ratio = {:.6}",
        t.anisotropy(),
        u.viscosity,
        u.lateral_ratio
    );
    Ok(())
}

fn main() -> viscodem::Result<()> {
    // A packing with 30 % more contacts along x (2nd harmonic) and a 4th harmonic.
    let psi = FourierPsi::new(5.4, vec![0.3, 0.1], vec![0.05, 0.0])?;
    let eta = 1.0; // target viscosity (Pa s)
    let state = PackingState {
        gamma: 0.9 * 1.0,
        a: 0.5,
        rho: 1.0,
        r: 0.98,
    };
    // Raw dashpot chosen so that both laws agree for an isotropic psi.
    let iso = psi.z() / (2.0 * std::f64::consts::PI);
    let eta_hat = dashpot_eq9::<D2>(state.a, state.rho, eta, state.r, iso, state.gamma)?;

    println!("psi(theta) = Z/2pi (1 + 0.3 cos 2t + 0.05 sin 2t + 0.1 cos 4t), Z = 5.4");
    println!("Voigt matrices [11 22 12] of eta_ijkl (eq. 4), eta = {eta}\n");
    let raw = eq4_analytic::<D2, _>(&psi, PsiPolicy::Error, &state, DashpotRule::Raw { eta_hat })?;
    let corrected =
        eq4_analytic::<D2, _>(&psi, PsiPolicy::Error, &state, DashpotRule::Eq9 { eta })?;
    let eq7 = Tensor4::<D2>::eq7(8.0 * eta / (5.0 * std::f64::consts::PI));
    print(&format!("raw (eta_hat = {eta_hat:.5})"), &raw)?;
    print("corrected (eq. 9)", &corrected)?;
    print("eq. 7, C = 8 eta / (5 pi)", &eq7)?;
    println!(
        "\ncorrected vs eq. 7: max relative difference {:.1e}; expected uniaxial 16/15 eta = {:.6}",
        corrected.relative_difference(&eq7),
        16.0 / 15.0 * eta
    );
    Ok(())
}
