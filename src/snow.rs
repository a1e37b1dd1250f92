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
    snow_density(rho)?;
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

/// The oedometric factor of eq. 8: the response `sigma_zz / epsdot_zz` of a laterally
/// confined isotropic linear viscous body (`epsdot_xx = epsdot_yy = 0`) over its
/// uniaxial response `eta`, `(1 - nu) / ((1 + nu)(1 - 2 nu))`: 1.2 for the corrected
/// assembly's `nu = 1/4` in 3D.
///
/// Derivation: with Lame `lambda = eta nu / ((1 + nu)(1 - 2 nu))`, `mu = eta / (2 (1 +
/// nu))`, confinement leaves `sigma_zz = (lambda + 2 mu) epsdot_zz`, and `lambda + 2 mu =
/// eta (1 - nu) / ((1 + nu)(1 - 2 nu))`.
///
/// Errors: `nu` not in `(-1, 1/2)`.
pub fn oedometric_factor(nu: f64) -> Result<f64> {
    if !(nu > -1.0 && nu < 0.5) {
        return Err(Error::OutOfRange {
            what: "Poisson ratio nu",
            value: nu,
            range: "(-1, 1/2)",
        });
    }
    Ok((1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu)))
}

/// The assembly's viscosity `eta` (eq. 8, the uniaxial response; Pa s) whose oedometric
/// response is the snow's compaction viscosity `eta_compaction` (Pa s, such as
/// [`crocus_viscosity`]: Crocus's viscosity relates the settlement rate of a laterally
/// confined layer to its overburden): `eta = eta_compaction / 1.2` for the corrected
/// assembly in 3D (`nu = 1/4`, [`oedometric_factor`]).
///
/// Errors: `eta_compaction` not finite and positive.
pub fn assembly_viscosity_3d(eta_compaction: f64) -> Result<f64> {
    Ok(positive("compaction viscosity (Pa s)", eta_compaction)? / oedometric_factor(0.25)?)
}

/// The particles' material density (kg/m^3) that gives an assembly of packing fraction
/// `phi` the snow's density `rho_snow` (kg/m^3): `rho_snow / phi`. In the paper's method a
/// particle is a piece of the viscous continuum, not an ice grain: the assembly's density
/// `gamma` (particle mass per specimen volume) is the snow's.
///
/// Errors: `rho_snow` not in `(0, 917]`, `phi` not in `(0, 1)`.
pub fn element_density(rho_snow: f64, phi: f64) -> Result<f64> {
    snow_density(rho_snow)?;
    crate::error::in_range(
        "packing fraction phi",
        phi,
        "(0, 1)",
        phi > 0.0 && phi < 1.0,
    )?;
    Ok(rho_snow / phi)
}

/// Checks a snow density: finite, in `(0, 917]` kg/m^3 (at most ice's).
fn snow_density(rho: f64) -> Result<f64> {
    positive("snow density (kg/m^3)", rho)?;
    crate::error::in_range("snow density (kg/m^3)", rho, "(0, 917]", rho <= ICE_DENSITY)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn oedometric_mapping() {
        approx::assert_relative_eq!(oedometric_factor(0.25).unwrap(), 1.2, max_relative = 1e-15);
        approx::assert_relative_eq!(oedometric_factor(0.0).unwrap(), 1.0, max_relative = 1e-15);
        approx::assert_relative_eq!(
            assembly_viscosity_3d(3.6e9).unwrap(),
            3.0e9,
            max_relative = 1e-15
        );
        approx::assert_relative_eq!(element_density(250.0, 0.625).unwrap(), 400.0);
        assert!(oedometric_factor(0.5).is_err() && oedometric_factor(f64::NAN).is_err());
        assert!(assembly_viscosity_3d(-1.0).is_err());
        assert!(element_density(250.0, 1.0).is_err() && element_density(1e4, 0.6).is_err());
    }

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
