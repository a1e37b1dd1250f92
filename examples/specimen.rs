//! Builds a disordered specimen and prints its report:
//! `cargo run --release --example specimen -- [phi] [polydispersity] [seed] [bond_gap]`
//! (disks), or `cargo run --release --example specimen -- 3d [n] [phi] [seed] [bond_gap]`
//! (spheres: `scene::sphere_packing`, default 4,000 spheres at `phi = 0.66`).
use viscodem::scene::{disordered_packing, sphere_packing, PackingParams};
fn main() -> viscodem::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let t = std::time::Instant::now();
    if args.first().map(String::as_str) == Some("3d") {
        let arg = |i: usize| args.get(i).and_then(|s| s.parse::<f64>().ok());
        let mut p = PackingParams {
            n: 4000,
            phi: 0.66,
            ..PackingParams::default()
        };
        p.n = arg(1).map_or(p.n, |v| v as usize);
        p.phi = arg(2).unwrap_or(p.phi);
        p.seed = arg(3).map_or(p.seed, |s| s as u64);
        p.bond_gap = arg(4).unwrap_or(p.bond_gap);
        let r = sphere_packing(&p)?.report()?;
        println!(
            "spheres: N = {}, phi = {:.3}, Z = {:.3}, rattlers (< 4 bonds) = {}, rows {}/{}, Q6 = {:.3}, psi degree-2/4 coefficients {:.3?} ({:.2} s)",
            r.n, r.phi, r.z, r.rattlers, r.top, r.bottom, r.q6, r.psi.coefficients(), t.elapsed().as_secs_f64()
        );
        return Ok(());
    }
    let arg = |i: usize| args.get(i - 1).and_then(|s| s.parse::<f64>().ok());
    let mut p = PackingParams::default();
    p.phi = arg(1).unwrap_or(p.phi);
    p.polydispersity = arg(2).unwrap_or(p.polydispersity);
    p.bond_gap = arg(4).unwrap_or(p.bond_gap);
    p.seed = arg(3).map(|s| s as u64).unwrap_or(p.seed);
    let r = disordered_packing(&p)?.report()?;
    println!(
        "N = {}, phi = {:.3}, Z = {:.3}, rattlers = {}, rows {}/{}, hexatic = {:.3}, psi a = {:.3?} b = {:.3?} ({:.2} s)",
        r.n, r.phi, r.z, r.rattlers, r.top, r.bottom, r.hexatic, r.psi.cos_coefficients(), r.psi.sin_coefficients(), t.elapsed().as_secs_f64()
    );
    Ok(())
}
