//! The parameter space: named, bounded, optionally with units.
//!
//! Every optimiser in hilbo works internally on the unit cube `[0, 1]^d`
//! (inputs scaled so that one set of lengthscale priors suits every problem);
//! the space maps between the user's coordinates and the cube:
//!
//! `u_j = (x_j - lower_j) / (upper_j - lower_j)`, `x_j = lower_j + u_j (upper_j - lower_j)`.
//!
//! A [`Space`] can only be built from valid bounds (finite, `lower < upper`,
//! unique non-empty names), so code holding one never re-checks them.

use serde::{Deserialize, Serialize};

/// Why a space or a point in it is invalid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SpaceError {
    /// The space has no parameters.
    #[error("a parameter space needs at least one parameter")]
    Empty,
    /// A parameter name is empty.
    #[error("parameter {index}: the name must not be empty")]
    EmptyName {
        /// Position of the parameter (0-based).
        index: usize,
    },
    /// Two parameters share a name.
    #[error("parameter name `{0}` appears more than once")]
    DuplicateName(String),
    /// A bound is NaN or infinite.
    #[error("parameter `{name}`: bounds must be finite, got lower = {lower}, upper = {upper}")]
    NonFiniteBound {
        /// Parameter name.
        name: String,
        /// Lower bound given.
        lower: f64,
        /// Upper bound given.
        upper: f64,
    },
    /// `lower >= upper`.
    #[error("parameter `{name}`: lower ({lower}) must be less than upper ({upper})")]
    EmptyRange {
        /// Parameter name.
        name: String,
        /// Lower bound given.
        lower: f64,
        /// Upper bound given.
        upper: f64,
    },
    /// A point has the wrong number of coordinates.
    #[error("point has {got} coordinates, the space has {expected} parameters")]
    WrongDimension {
        /// Parameters in the space.
        expected: usize,
        /// Coordinates given.
        got: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("parameter `{name}`: value {value} is not finite")]
    NonFiniteValue {
        /// Parameter name.
        name: String,
        /// Value given.
        value: f64,
    },
    /// A coordinate is outside its bounds.
    #[error("parameter `{name}`: value {value} is outside [{lower}, {upper}]")]
    OutOfBounds {
        /// Parameter name.
        name: String,
        /// Value given.
        value: f64,
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
}

/// One bounded parameter (serde: the fields `name`, `lower`, `upper` and
/// an optional `unit`; any other field is an error).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parameter {
    name: String,
    lower: f64,
    upper: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    unit: Option<String>,
}

impl Parameter {
    /// A parameter named `name` on `[lower, upper]`.
    ///
    /// # Errors
    /// [`SpaceError::EmptyName`], [`SpaceError::NonFiniteBound`] or
    /// [`SpaceError::EmptyRange`].
    pub fn new(name: impl Into<String>, lower: f64, upper: f64) -> Result<Self, SpaceError> {
        let p = Self {
            name: name.into(),
            lower,
            upper,
            unit: None,
        };
        p.check(0)?;
        Ok(p)
    }

    /// The same parameter with a unit (for display only).
    pub fn with_unit(mut self, unit: impl Into<String>) -> Self {
        self.unit = Some(unit.into());
        self
    }

    fn check(&self, index: usize) -> Result<(), SpaceError> {
        if self.name.trim().is_empty() {
            return Err(SpaceError::EmptyName { index });
        }
        if !(self.lower.is_finite() && self.upper.is_finite()) {
            return Err(SpaceError::NonFiniteBound {
                name: self.name.clone(),
                lower: self.lower,
                upper: self.upper,
            });
        }
        if self.lower >= self.upper {
            return Err(SpaceError::EmptyRange {
                name: self.name.clone(),
                lower: self.lower,
                upper: self.upper,
            });
        }
        Ok(())
    }

    /// The name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The lower bound.
    pub fn lower(&self) -> f64 {
        self.lower
    }
    /// The upper bound.
    pub fn upper(&self) -> f64 {
        self.upper
    }
    /// The unit, if one was given.
    pub fn unit(&self) -> Option<&str> {
        self.unit.as_deref()
    }
    /// `upper - lower`.
    pub fn width(&self) -> f64 {
        self.upper - self.lower
    }
}

/// The serialised form of a space: `[[parameter]]` tables in TOML (any
/// other top-level field is an error).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpaceSpec {
    parameter: Vec<Parameter>,
}

/// A box of named parameters.
///
/// Deserialises from TOML of the form
///
/// ```toml
/// [[parameter]]
/// name = "peak_force"
/// lower = 100.0
/// upper = 300.0
/// unit = "N"
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SpaceSpec", into = "SpaceSpec")]
pub struct Space {
    parameters: Vec<Parameter>,
}

impl TryFrom<SpaceSpec> for Space {
    type Error = SpaceError;
    fn try_from(spec: SpaceSpec) -> Result<Self, SpaceError> {
        Space::new(spec.parameter)
    }
}

impl From<Space> for SpaceSpec {
    fn from(s: Space) -> Self {
        SpaceSpec {
            parameter: s.parameters,
        }
    }
}

impl Space {
    /// A space from its parameters.
    ///
    /// # Errors
    /// [`SpaceError`] for an empty list, a bad parameter or a duplicate name.
    ///
    /// ```
    /// # use hilbo_core::space::{Parameter, Space};
    /// let space = Space::new(vec![
    ///     Parameter::new("onset", 0.0, 40.0)?,
    ///     Parameter::new("peak_force", 100.0, 300.0)?.with_unit("N"),
    /// ])?;
    /// assert_eq!(space.to_unit(&[10.0, 200.0])?, vec![0.25, 0.5]);
    /// # Ok::<(), hilbo_core::space::SpaceError>(())
    /// ```
    pub fn new(parameters: Vec<Parameter>) -> Result<Self, SpaceError> {
        if parameters.is_empty() {
            return Err(SpaceError::Empty);
        }
        for (i, p) in parameters.iter().enumerate() {
            p.check(i)?;
            if parameters[..i].iter().any(|q| q.name == p.name) {
                return Err(SpaceError::DuplicateName(p.name.clone()));
            }
        }
        Ok(Self { parameters })
    }

    /// A space of `bounds.len()` parameters named `x1, x2, ...`.
    ///
    /// # Errors
    /// As [`Space::new`].
    pub fn from_bounds(bounds: &[(f64, f64)]) -> Result<Self, SpaceError> {
        let params = bounds
            .iter()
            .enumerate()
            .map(|(i, &(lo, hi))| Parameter::new(format!("x{}", i + 1), lo, hi))
            .collect::<Result<Vec<_>, _>>()?;
        Self::new(params)
    }

    /// The unit cube `[0, 1]^dim`.
    ///
    /// # Panics
    /// If `dim == 0`.
    pub fn unit_cube(dim: usize) -> Self {
        assert!(dim > 0, "the unit cube needs at least one dimension");
        Self::from_bounds(&vec![(0.0, 1.0); dim]).expect("unit bounds are valid")
    }

    /// Number of parameters.
    pub fn dim(&self) -> usize {
        self.parameters.len()
    }

    /// The parameters, in order.
    pub fn parameters(&self) -> &[Parameter] {
        &self.parameters
    }

    /// Position of the parameter called `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.parameters.iter().position(|p| p.name == name)
    }

    /// Check that `x` is a finite point inside the box.
    ///
    /// # Errors
    /// [`SpaceError::WrongDimension`], [`SpaceError::NonFiniteValue`] or
    /// [`SpaceError::OutOfBounds`], naming the parameter.
    pub fn check(&self, x: &[f64]) -> Result<(), SpaceError> {
        self.check_dim(x.len())?;
        for (p, &v) in self.parameters.iter().zip(x) {
            if !v.is_finite() {
                return Err(SpaceError::NonFiniteValue {
                    name: p.name.clone(),
                    value: v,
                });
            }
            if v < p.lower || v > p.upper {
                return Err(SpaceError::OutOfBounds {
                    name: p.name.clone(),
                    value: v,
                    lower: p.lower,
                    upper: p.upper,
                });
            }
        }
        Ok(())
    }

    fn check_dim(&self, got: usize) -> Result<(), SpaceError> {
        if got != self.dim() {
            return Err(SpaceError::WrongDimension {
                expected: self.dim(),
                got,
            });
        }
        Ok(())
    }

    /// Map a point of the box to the unit cube.
    ///
    /// # Errors
    /// As [`Space::check`].
    pub fn to_unit(&self, x: &[f64]) -> Result<Vec<f64>, SpaceError> {
        self.check(x)?;
        Ok(self
            .parameters
            .iter()
            .zip(x)
            .map(|(p, &v)| ((v - p.lower) / p.width()).clamp(0.0, 1.0))
            .collect())
    }

    /// Map a point of the unit cube to the box. Coordinates are clamped to
    /// `[0, 1]` first, so the result is always inside the bounds.
    ///
    /// # Errors
    /// [`SpaceError::WrongDimension`] or [`SpaceError::NonFiniteValue`].
    pub fn from_unit(&self, u: &[f64]) -> Result<Vec<f64>, SpaceError> {
        self.check_dim(u.len())?;
        self.parameters
            .iter()
            .zip(u)
            .map(|(p, &v)| {
                if !v.is_finite() {
                    return Err(SpaceError::NonFiniteValue {
                        name: p.name.clone(),
                        value: v,
                    });
                }
                let x = p.lower + v.clamp(0.0, 1.0) * p.width();
                Ok(x.clamp(p.lower, p.upper))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn space() -> Space {
        Space::new(vec![
            Parameter::new("a", -1.0, 1.0).unwrap(),
            Parameter::new("b", 10.0, 20.0).unwrap().with_unit("N"),
        ])
        .unwrap()
    }

    #[test]
    fn rejects_bad_spaces() {
        assert_eq!(Space::new(vec![]), Err(SpaceError::Empty));
        assert!(matches!(
            Parameter::new("a", 1.0, 1.0),
            Err(SpaceError::EmptyRange { .. })
        ));
        assert!(matches!(
            Parameter::new("a", f64::NAN, 1.0),
            Err(SpaceError::NonFiniteBound { .. })
        ));
        let dup = vec![
            Parameter::new("a", 0.0, 1.0).unwrap(),
            Parameter::new("a", 0.0, 2.0).unwrap(),
        ];
        assert_eq!(Space::new(dup), Err(SpaceError::DuplicateName("a".into())));
    }

    #[test]
    fn checks_points() {
        let s = space();
        assert!(s.check(&[0.0, 15.0]).is_ok());
        assert!(matches!(
            s.check(&[0.0]),
            Err(SpaceError::WrongDimension {
                expected: 2,
                got: 1
            })
        ));
        assert!(matches!(
            s.check(&[0.0, 21.0]),
            Err(SpaceError::OutOfBounds { ref name, .. }) if name == "b"
        ));
        assert!(matches!(
            s.check(&[f64::NAN, 15.0]),
            Err(SpaceError::NonFiniteValue { .. })
        ));
    }

    #[test]
    fn toml_round_trip_and_validation() {
        let text = r#"
            [[parameter]]
            name = "a"
            lower = -1.0
            upper = 1.0

            [[parameter]]
            name = "b"
            lower = 10.0
            upper = 20.0
            unit = "N"
        "#;
        let s: Space = toml::from_str(text).unwrap();
        assert_eq!(s, space());
        let bad = "[[parameter]]\nname = \"a\"\nlower = 2.0\nupper = 1.0\n";
        let err = toml::from_str::<Space>(bad).unwrap_err().to_string();
        assert!(
            err.contains("lower (2) must be less than upper (1)"),
            "{err}"
        );
    }

    #[test]
    fn unknown_fields_are_errors_naming_the_field() {
        let param = "[[parameter]]\nname = \"a\"\nlower = 0.0\nupper = 1.0\n";
        for (text, field) in [
            (format!("{param}step = 5\n"), "step"),
            (format!("{param}units = \"N\"\n"), "units"),
            (format!("dims = 2\n{param}"), "dims"),
            (
                "[[parameter]]\nname = \"a\"\nlowr = 0.0\nupper = 1.0\n".to_string(),
                "lowr",
            ),
        ] {
            let err = toml::from_str::<Space>(&text).unwrap_err().to_string();
            assert!(err.contains(field), "{field}: {err}");
        }
        assert!(toml::from_str::<Space>(&format!("{param}unit = \"N\"\n")).is_ok());
    }

    proptest! {
        #[test]
        fn unit_round_trip(u0 in 0.0..=1.0f64, u1 in 0.0..=1.0f64) {
            let s = space();
            let x = s.from_unit(&[u0, u1]).unwrap();
            prop_assert!(s.check(&x).is_ok());
            let back = s.to_unit(&x).unwrap();
            prop_assert!((back[0] - u0).abs() < 1e-12 && (back[1] - u1).abs() < 1e-12);
        }

        #[test]
        fn from_unit_always_in_bounds(u0 in -10.0..10.0f64, u1 in -10.0..10.0f64) {
            let s = space();
            let x = s.from_unit(&[u0, u1]).unwrap();
            prop_assert!(s.check(&x).is_ok());
        }
    }
}
