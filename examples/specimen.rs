//! Builds the paper specimen and prints its report.
use viscodem::scene::paper_specimen;
fn main() -> viscodem::Result<()> {
    let t = std::time::Instant::now();
    let s = paper_specimen()?;
    let r = s.report()?;
    println!("{:?} in {:?}", r, t.elapsed());
    Ok(())
}
