//! Real snow: material parameters for creep runs.

use crate::error::{positive, Error, Result};

/// Density of ice (kg/m^3).
pub const ICE_DENSITY: f64 = 917.0;

/// Compactive viscosity of dry snow from the Crocus snow model (Vionnet et al. 2012,
/// Geosci. Model Dev. 5, eq. 12 without the liquid-water and grain-type factors):
///
/// `eta = 7.62237e6 (rho / 250) exp(0.023 rho + 0.1 min(10, |T - 273.15|))` Pa s,
///
/// `rho` the snow (bulk) density in kg/m^3, `T` the temperature in K. At 250 kg/m^3 and
/// -5 C it is 3.95e9 Pa s; the typical range of seasonal snow is 1e9-1e11 Pa s.
///
/// Errors: `rho` not in `(0, 917]`, `T` not finite or above 273.15 K (wet snow is outside
/// the formula).
pub fn crocus_viscosity(rho: f64, temperature: f64) -> Result<f64> {
    positive("snow density (kg/m^3)", rho)?;
    if rho > ICE_DENSITY {
        return Err(Error::OutOfRange {
            what: "snow density (kg/m^3)",
            value: rho,
            range: "(0, 917]",
        });
    }
    positive("temperature (K)", temperature)?;
    if temperature > 273.15 {
        return Err(Error::OutOfRange {
            what: "temperature (K) of dry snow",
            value: temperature,
            range: "(0, 273.15]",
        });
    }
    let dt = (temperature - 273.15).abs().min(10.0);
    Ok(7.62237e6 * (rho / 250.0) * (0.023 * rho + 0.1 * dt).exp())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crocus_values() {
        // 250 kg/m^3 at -5 C: 7.62237e6 * exp(5.75 + 0.5).
        let e = crocus_viscosity(250.0, 268.15).unwrap();
        approx::assert_relative_eq!(e, 7.62237e6 * (6.25f64).exp(), max_relative = 1e-12);
        assert!(e > 1e9 && e < 1e11);
        // The temperature term saturates at 10 K below freezing.
        approx::assert_relative_eq!(
            crocus_viscosity(300.0, 253.15).unwrap(),
            crocus_viscosity(300.0, 243.15).unwrap(),
            max_relative = 1e-15
        );
        assert!(crocus_viscosity(0.0, 260.0).is_err());
        assert!(crocus_viscosity(1000.0, 260.0).is_err());
        assert!(crocus_viscosity(300.0, 274.0).is_err());
        assert!(crocus_viscosity(300.0, f64::NAN).is_err());
    }
}
