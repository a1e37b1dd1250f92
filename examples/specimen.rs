//! Builds a disordered specimen and prints its report:
//! `cargo run --release --example specimen -- [phi] [polydispersity] [seed] [bond_gap]`
use viscodem::scene::{disordered_packing, PackingParams};
fn main() -> viscodem::Result<()> {
    let arg = |i: usize| std::env::args().nth(i).and_then(|s| s.parse::<f64>().ok());
    let mut p = PackingParams::default();
    p.phi = arg(1).unwrap_or(p.phi);
    p.polydispersity = arg(2).unwrap_or(p.polydispersity);
    p.bond_gap = arg(4).unwrap_or(p.bond_gap);
    p.seed = arg(3).map(|s| s as u64).unwrap_or(p.seed);
    let t = std::time::Instant::now();
    let r = disordered_packing(&p)?.report()?;
    println!(
        "N = {}, phi = {:.3}, Z = {:.3}, rattlers = {}, rows {}/{}, hexatic = {:.3}, psi a = {:.3?} b = {:.3?} ({:.2} s)",
        r.n, r.phi, r.z, r.rattlers, r.top, r.bottom, r.hexatic, r.psi.cos_coefficients(), r.psi.sin_coefficients(), t.elapsed().as_secs_f64()
    );
    Ok(())
}
