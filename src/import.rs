//! Real particle data in: particle lists from CSV, as a tomography segmentation exports
//! them, and LAMMPS `atom_style sphere` data files with their bonds.
//!
//! Both readers return an [`Imported`] set: validated [`Particles`] (positions in m,
//! radii in m, masses in kg, or kg per unit thickness for disks), the bonds the file
//! lists (if any) and the file's ids. A line that cannot be read is refused with
//! [`Error::Parse`], naming the file's kind, the line (from 1) and what is wrong; the
//! particles then go through [`Particles::new`]'s validation like any other.
//!
//! **CSV** ([`read_csv`]): one particle per line, columns `x, y[, z], r[, group]`
//! (positions and radius in m; `group` one of `free`, `bottom`, `top` or `0`, `1`, `2`),
//! separated by commas, semicolons, tabs or spaces; `#` starts a comment. An optional
//! header names the columns in any order (`x`, `y`, `z`, `r` or `radius`, `d` or
//! `diameter`, `group`; other columns are refused, so that a misspelt one is not read as
//! something else). Masses come from [`CsvOptions::density`]: `rho pi r^2` per unit
//! thickness for disks, `rho 4/3 pi r^3` for spheres.
//!
//! **LAMMPS** ([`read_lammps_data`]): the `Atoms` section of `atom_style sphere` (`id type
//! diameter density x y z`, image flags optional), `Velocities` (`id vx vy vz`, angular
//! velocities ignored) and `Bonds` (`id type atom1 atom2`, each a contact of touching
//! distance `a_i + a_j`); `Masses` and coefficient sections are skipped, other sections
//! refused. A disk file must have `z = 0`. Masses as [`LammpsMass`] says: from the
//! density with LAMMPS's sphere volume `4/3 pi r^3` (what `atom_style sphere` assigns), or
//! one mass for all (what a deck's `set group all mass m` does).

use crate::contact::ContactList;
use crate::error::{Error, Result};
use crate::particles::{Group, ParticleStorage, Particles};
use crate::space::{Space, Vector, D2};

/// What a reader imported (module docs).
#[derive(Debug, Clone)]
pub struct Imported<S: Space = D2> {
    /// The particles, validated, in the file's order (LAMMPS: sorted by atom id).
    pub particles: Particles<S>,
    /// The bonds the file lists (LAMMPS `Bonds`), `None` when it lists none.
    pub bonds: Option<ContactList<S>>,
    /// Each particle's id in the file: the LAMMPS atom id, or the CSV data line's
    /// number (1 for the first particle).
    pub ids: Vec<u64>,
    /// The box of a LAMMPS file, `(lo, hi)` along x, y, z (m); `None` for CSV.
    pub bounds: Option<[(f64, f64); 3]>,
}

impl<S: Space> Imported<S> {
    /// The imported particles as a [`crate::scene::Specimen`]: the file's bonds, or every
    /// touching pair (`|r| <= a_i + a_j`) when it has none; the box of the particles'
    /// envelope; the mean radius and the mean material density (mass over particle
    /// measure). Its [`report`](crate::scene::Specimen::report) describes the data (`N`,
    /// `phi`, `Z`, rattlers, fabric).
    ///
    /// Errors: those of [`ContactList::detect`].
    pub fn specimen(&self) -> Result<crate::scene::Specimen<S>> {
        let p = &self.particles;
        let bonds = match &self.bonds {
            Some(b) => b.clone(),
            None => ContactList::detect(p.positions(), p.radii())?,
        };
        let e = crate::measure::Extent::<S>::bounding(p.positions(), p.radii()).size();
        let n = p.len() as f64;
        Ok(crate::scene::Specimen {
            particles: p.clone(),
            width: e.get(0),
            height: e.get(S::AXIS),
            a: p.radii().iter().sum::<f64>() / n,
            rho: p
                .masses()
                .iter()
                .zip(p.radii())
                .map(|(m, &r)| m / S::particle_measure(r))
                .sum::<f64>()
                / n,
            bonds,
        })
    }
}

/// How [`read_csv`] reads a file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CsvOptions {
    /// Material density (kg/m^3) the masses come from.
    pub density: f64,
}

impl Default for CsvOptions {
    /// Ice (917 kg/m^3).
    fn default() -> Self {
        Self {
            density: crate::snow::ICE_DENSITY,
        }
    }
}

/// How [`read_lammps_data`] assigns masses.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum LammpsMass {
    /// `density 4/3 pi r^3` from the `Atoms` line (LAMMPS's `atom_style sphere`).
    #[default]
    FromDensity,
    /// The same mass for every particle (kg; a deck's `set group all mass m`).
    Each(f64),
}

fn parse_err(kind: &'static str, line: usize, message: impl Into<String>) -> Error {
    Error::Parse {
        kind,
        line,
        message: message.into(),
    }
}

fn number(kind: &'static str, line: usize, what: &str, token: &str) -> Result<f64> {
    let v: f64 = token
        .parse()
        .map_err(|_| parse_err(kind, line, format!("{what}: `{token}` is not a number")))?;
    if !v.is_finite() {
        return Err(parse_err(
            kind,
            line,
            format!("{what}: `{token}` is not finite"),
        ));
    }
    Ok(v)
}

fn group_of(line: usize, token: &str) -> Result<Group> {
    Group::from_name(token).ok_or_else(|| {
        parse_err(
            "CSV",
            line,
            format!("group: `{token}` is none of free, bottom, top, 0, 1, 2"),
        )
    })
}

/// A CSV column.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Column {
    Coord(usize),
    Radius,
    Diameter,
    Group,
}

fn split(line: &str) -> Vec<&str> {
    line.split(|c: char| c == ',' || c == ';' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .collect()
}

/// Reads particles from CSV text (module docs): `S::DIM` coordinates and a radius per
/// line, optionally a group.
///
/// Errors: [`Error::Parse`] for a line that cannot be read (a token that is not a number,
/// a wrong column count, an unknown header column or group), [`Error::Empty`] for a file
/// with no particle, a density that is not finite and positive, and those of
/// [`Particles::new`] (a radius that is not positive, coincident centres).
pub fn read_csv<S: Space>(text: &str, options: CsvOptions) -> Result<Imported<S>> {
    const KIND: &str = "CSV";
    crate::error::positive("CSV density (kg/m^3)", options.density)?;
    let dim = S::DIM;
    let mut columns: Option<Vec<Column>> = None;
    let (mut x, mut r, mut g, mut ids) = (vec![], vec![], vec![], vec![]);
    for (k, raw) in text.lines().enumerate() {
        let line = k + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let tokens = split(content);
        let is_header =
            x.is_empty() && columns.is_none() && tokens.iter().any(|t| t.parse::<f64>().is_err());
        if is_header {
            let mut cols = vec![];
            for t in &tokens {
                cols.push(match t.to_ascii_lowercase().as_str() {
                    "x" => Column::Coord(0),
                    "y" => Column::Coord(1),
                    "z" if dim == 3 => Column::Coord(2),
                    "r" | "radius" => Column::Radius,
                    "d" | "diameter" => Column::Diameter,
                    "group" => Column::Group,
                    other => {
                        return Err(parse_err(
                            KIND,
                            line,
                            format!(
                                "header column `{other}` is none of x, y{}, r, radius, d, diameter, group",
                                if dim == 3 { ", z" } else { "" }
                            ),
                        ))
                    }
                });
            }
            for need in 0..dim {
                if !cols.contains(&Column::Coord(need)) {
                    return Err(parse_err(
                        KIND,
                        line,
                        format!("header has no column `{}`", ["x", "y", "z"][need]),
                    ));
                }
            }
            let sizes = cols
                .iter()
                .filter(|c| matches!(c, Column::Radius | Column::Diameter))
                .count();
            if sizes != 1 {
                return Err(parse_err(
                    KIND,
                    line,
                    "header needs exactly one of r, radius, d, diameter",
                ));
            }
            columns = Some(cols);
            continue;
        }
        let cols = match &columns {
            Some(c) => c.clone(),
            None => {
                // No header: x, y[, z], r[, group].
                let mut c: Vec<Column> = (0..dim).map(Column::Coord).collect();
                c.push(Column::Radius);
                if tokens.len() == dim + 2 {
                    c.push(Column::Group);
                }
                c
            }
        };
        if tokens.len() != cols.len() {
            return Err(parse_err(
                KIND,
                line,
                format!(
                    "{} columns, expected {} ({})",
                    tokens.len(),
                    cols.len(),
                    if columns.is_some() {
                        "as the header names"
                    } else if dim == 2 {
                        "x, y, r[, group]"
                    } else {
                        "x, y, z, r[, group]"
                    }
                ),
            ));
        }
        let mut p = S::Vector::ZERO;
        let (mut radius, mut group) = (f64::NAN, Group::Free);
        for (c, t) in cols.iter().zip(&tokens) {
            match c {
                Column::Coord(a) => p.set(*a, number(KIND, line, ["x", "y", "z"][*a], t)?),
                Column::Radius => radius = number(KIND, line, "radius", t)?,
                Column::Diameter => radius = 0.5 * number(KIND, line, "diameter", t)?,
                Column::Group => group = group_of(line, t)?,
            }
        }
        if radius <= 0.0 {
            return Err(parse_err(
                KIND,
                line,
                format!("radius {radius} is not positive"),
            ));
        }
        x.push(p);
        r.push(radius);
        g.push(group);
        ids.push(x.len() as u64);
    }
    if x.is_empty() {
        return Err(Error::Empty {
            what: "particles of the CSV file",
        });
    }
    let m: Vec<f64> = r
        .iter()
        .map(|&a| options.density * S::particle_measure(a))
        .collect();
    let n = x.len();
    Ok(Imported {
        particles: Particles::new(x, vec![S::Vector::ZERO; n], r, m, g)?,
        bonds: None,
        ids,
        bounds: None,
    })
}

/// Reads a LAMMPS `atom_style sphere` data file (module docs). Every particle is
/// [`Group::Free`]: a deck's groups are regions of its input script, not of the data.
///
/// Errors: [`Error::Parse`] for a line that cannot be read (a header or section line with
/// the wrong number of numbers, an atom style other than `sphere`, an unknown section, an
/// atom count that differs from the header's, a duplicate or unknown atom id, a nonzero `z`
/// in a disk file), [`Error::Empty`] for a file with no atom, and those of
/// [`Particles::new`] and [`ContactList::push`].
pub fn read_lammps_data<S: Space>(text: &str, mass: LammpsMass) -> Result<Imported<S>> {
    const KIND: &str = "LAMMPS data";
    if let LammpsMass::Each(m) = mass {
        crate::error::positive("LAMMPS mass of each particle (kg)", m)?;
    }
    let mut bounds = [(0.0, 0.0); 3];
    let (mut natoms, mut nbonds) = (None, None);
    let mut section: Option<String> = None;
    // Atoms: (id, diameter, density, position, line).
    let mut atoms: Vec<(u64, f64, f64, S::Vector, usize)> = vec![];
    let mut velocities: Vec<(u64, S::Vector, usize)> = vec![];
    let mut bonds: Vec<(u64, u64, usize)> = vec![];
    for (k, raw) in text.lines().enumerate().skip(1) {
        let line = k + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let tokens: Vec<&str> = content.split_whitespace().collect();
        let starts_alpha = tokens[0].chars().next().is_some_and(|c| c.is_alphabetic());
        if starts_alpha {
            let name = content.to_string();
            check_section(&name, raw, line)?;
            section = Some(name);
            continue;
        }
        let nums = |from: usize, count: usize, what: &str| -> Result<Vec<f64>> {
            tokens[from..from + count]
                .iter()
                .map(|t| number(KIND, line, what, t))
                .collect()
        };
        let id = |t: &str| -> Result<u64> {
            t.parse()
                .map_err(|_| parse_err(KIND, line, format!("`{t}` is not an id")))
        };
        match section.as_deref() {
            None => {
                // Header: "N atoms", "N bonds", "lo hi xlo xhi", ...
                let rest = tokens[1..].join(" ");
                match rest.as_str() {
                    "atoms" => natoms = Some(id(tokens[0])?),
                    "bonds" => nbonds = Some(id(tokens[0])?),
                    _ if tokens.len() == 4 && ["xlo", "ylo", "zlo"].contains(&tokens[2]) => {
                        let a = ["xlo", "ylo", "zlo"]
                            .iter()
                            .position(|&s| s == tokens[2])
                            .unwrap_or(0);
                        let v = nums(0, 2, "box bound")?;
                        bounds[a] = (v[0], v[1]);
                    }
                    // Counts and settings viscodem has no use for (types, angles, tilt).
                    _ => {}
                }
            }
            Some("Atoms") => atoms.push(atom_row::<S>(&tokens, line)?),
            Some("Velocities") => {
                if tokens.len() < 4 {
                    return Err(parse_err(
                        KIND,
                        line,
                        "expected id vx vy vz (angular velocities optional)",
                    ));
                }
                let v = nums(1, 3, "velocity")?;
                let mut u = S::Vector::ZERO;
                for (a, &c) in v.iter().enumerate().take(S::DIM) {
                    u.set(a, c);
                }
                velocities.push((id(tokens[0])?, u, line));
            }
            Some("Bonds") => {
                if tokens.len() != 4 {
                    return Err(parse_err(KIND, line, "expected id type atom1 atom2"));
                }
                bonds.push((id(tokens[2])?, id(tokens[3])?, line));
            }
            // Masses and coefficients: a deck's business.
            Some(_) => {}
        }
    }
    if atoms.is_empty() {
        return Err(Error::Empty {
            what: "atoms of the LAMMPS data file",
        });
    }
    check_count(
        "atoms",
        natoms,
        atoms.len(),
        atoms.last().map_or(0, |a| a.4),
    )?;
    check_count(
        "bonds",
        nbonds,
        bonds.len(),
        bonds.last().map_or(1, |b| b.2),
    )?;
    atoms.sort_by_key(|a| a.0);
    let index = id_index(atoms.iter().map(|a| (a.0, a.4)))?;
    let n = atoms.len();
    let mut v = vec![S::Vector::ZERO; n];
    for (id, u, line) in velocities {
        let &i = index
            .get(&id)
            .ok_or_else(|| parse_err(KIND, line, format!("velocity of unknown atom {id}")))?;
        v[i] = u;
    }
    let radii: Vec<f64> = atoms.iter().map(|a| 0.5 * a.1).collect();
    let masses: Vec<f64> = atoms
        .iter()
        .zip(&radii)
        .map(|(a, r)| match mass {
            LammpsMass::FromDensity => a.2 * 4.0 / 3.0 * std::f64::consts::PI * r * r * r,
            LammpsMass::Each(m) => m,
        })
        .collect();
    let x: Vec<S::Vector> = atoms.iter().map(|a| a.3).collect();
    let ids: Vec<u64> = atoms.iter().map(|a| a.0).collect();
    let bonds = if bonds.is_empty() {
        None
    } else {
        let mut list = ContactList::<S>::empty();
        for (a, b, line) in bonds {
            let look = |id: u64| {
                index
                    .get(&id)
                    .copied()
                    .ok_or_else(|| parse_err(KIND, line, format!("bond to unknown atom {id}")))
            };
            let (i, j) = (look(a)?, look(b)?);
            list.push(i, j, radii[i] + radii[j])
                .map_err(|e| parse_err(KIND, line, e.to_string()))?;
        }
        Some(list)
    };
    Ok(Imported {
        particles: Particles::new(x, v, radii, masses, vec![Group::Free; n])?,
        bonds,
        ids,
        bounds: Some(bounds),
    })
}

/// Each atom id's position among `(id, line)` in order; an id given twice is refused at
/// its line.
fn id_index(
    ids: impl ExactSizeIterator<Item = (u64, usize)>,
) -> Result<std::collections::HashMap<u64, usize>> {
    let mut index = std::collections::HashMap::with_capacity(ids.len());
    for (i, (id, line)) in ids.enumerate() {
        if index.insert(id, i).is_some() {
            let message = format!("atom id {id} appears twice");
            return Err(parse_err("LAMMPS data", line, message));
        }
    }
    Ok(index)
}

/// A LAMMPS data section's header line: the sections read (`Atoms` of style `sphere`,
/// `Velocities`, `Bonds`) and skipped (`Masses`, coefficients); any other is refused.
fn check_section(name: &str, raw: &str, line: usize) -> Result<()> {
    const KIND: &str = "LAMMPS data";
    match name {
        "Atoms" => {
            if let Some(style) = raw.split('#').nth(1).map(str::trim) {
                if !style.is_empty() && style != "sphere" {
                    return Err(parse_err(
                        KIND,
                        line,
                        format!("atom style `{style}`: only `sphere` is read"),
                    ));
                }
            }
            Ok(())
        }
        "Velocities" | "Bonds" | "Masses" | "Pair Coeffs" | "Bond Coeffs" => Ok(()),
        other => Err(parse_err(
            KIND,
            line,
            format!(
                "section `{other}`: only Atoms (sphere), Velocities, Bonds, Masses and coefficient sections are read"
            ),
        )),
    }
}

/// One `Atoms` row of style `sphere`: `id type diameter density x y z` (image flags
/// optional), as `(id, diameter, density, position, line)`.
fn atom_row<S: Space>(tokens: &[&str], line: usize) -> Result<(u64, f64, f64, S::Vector, usize)> {
    const KIND: &str = "LAMMPS data";
    if !(tokens.len() == 7 || tokens.len() == 10) {
        return Err(parse_err(
            KIND,
            line,
            format!(
                "{} columns, expected 7 (id type diameter density x y z) or 10 (with image flags)",
                tokens.len()
            ),
        ));
    }
    let v: Vec<f64> = tokens[2..7]
        .iter()
        .map(|t| number(KIND, line, "atom value", t))
        .collect::<Result<_>>()?;
    let mut p = S::Vector::ZERO;
    for a in 0..S::DIM {
        p.set(a, v[2 + a]);
    }
    if S::DIM == 2 && v[4] != 0.0 {
        return Err(parse_err(
            KIND,
            line,
            format!("z = {} in a disk file (2D needs z = 0)", v[4]),
        ));
    }
    if !(v[0] > 0.0 && v[1] > 0.0) {
        return Err(parse_err(
            KIND,
            line,
            format!("diameter {} and density {} must be positive", v[0], v[1]),
        ));
    }
    let id = tokens[0]
        .parse()
        .map_err(|_| parse_err(KIND, line, format!("`{}` is not an id", tokens[0])))?;
    Ok((id, v[0], v[1], p, line))
}

/// The header's count of `what` (if it declares one) against the section's rows.
fn check_count(what: &str, declared: Option<u64>, rows: usize, last_line: usize) -> Result<()> {
    match declared {
        Some(n) if n != rows as u64 => Err(parse_err(
            "LAMMPS data",
            last_line,
            format!(
                "the header declares {n} {what}, the {} section has {rows}",
                if what == "atoms" { "Atoms" } else { "Bonds" }
            ),
        )),
        _ => Ok(()),
    }
}

/// [`read_csv`] of a file.
///
/// Errors: [`Error::Io`] when it cannot be read, and those of [`read_csv`].
pub fn read_csv_file<S: Space>(
    path: impl AsRef<std::path::Path>,
    options: CsvOptions,
) -> Result<Imported<S>> {
    read_csv(&crate::error::read_text(path.as_ref())?, options)
}

/// [`read_lammps_data`] of a file.
///
/// Errors: [`Error::Io`] when it cannot be read, and those of [`read_lammps_data`].
pub fn read_lammps_data_file<S: Space>(
    path: impl AsRef<std::path::Path>,
    mass: LammpsMass,
) -> Result<Imported<S>> {
    read_lammps_data(&crate::error::read_text(path.as_ref())?, mass)
}
