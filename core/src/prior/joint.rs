//! Priors over several parameters at once, mixed with the one-dimensional families: each
//! `[prior.KEY]` table is a [`PriorTable`], a family for the parameter KEY or a
//! [`JointPrior`] over the parameters it names. With a joint table present the prior is a
//! [`BlockPrior`]; with none, the [`ProductPrior`] as before.
//!
//! A posterior as prior (`type = "from_run"`, sequential updating): a second run on data D2
//! whose prior is a fit of the first run's posterior p(θ | D1) estimates, as its ln Z,
//! ln p(D2 | D1), up to the error of the fit. ln p(D1) + ln p(D2 | D1) = ln p(D1, D2) holds
//! only as far as the fit matches the first posterior (its tails above all).

use super::{Prior, ProductPrior, Univariate};
use crate::{BuildContext, Error};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

mod block;
mod from_run;
mod mvn;

pub use block::BlockPrior;
use block::{Block, Piece};

/// One `[prior.KEY]` table: a one-dimensional family of the parameter KEY, or a joint prior
/// (its `type` is `multivariate_normal` or `from_run`) over the `parameters` it lists, KEY
/// then being only the block's name.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum PriorTable {
    Univariate(Univariate),
    Joint(JointPrior),
}

/// `type`s of the joint priors.
const JOINT_TYPES: [&str; 2] = ["multivariate_normal", "from_run"];

impl PriorTable {
    /// Whether a table of this `type` is a joint prior (else a one-dimensional family).
    pub fn is_joint_type(ty: &str) -> bool {
        JOINT_TYPES.contains(&ty)
    }
}

impl<'de> Deserialize<'de> for PriorTable {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error as _;
        let table = toml::Table::deserialize(d)?;
        let joint = table.get("type").and_then(|t| t.as_str()).is_some_and(PriorTable::is_joint_type);
        let value = toml::Value::Table(table);
        if joint {
            value.try_into().map(PriorTable::Joint).map_err(|e: toml::de::Error| D::Error::custom(e.message()))
        } else {
            value.try_into().map(PriorTable::Univariate).map_err(|e: toml::de::Error| D::Error::custom(e.message()))
        }
    }
}

/// How a `from_run` prior is fitted to the earlier run's samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunFit {
    /// One multivariate normal: the sample mean and covariance.
    #[default]
    Gaussian,
    /// A mixture of `components` multivariate normals, by EM (deterministic).
    Mixture,
}

/// A prior over several named parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum JointPrior {
    /// Multivariate normal over `parameters`: `mean` and `covariance` (symmetric positive
    /// definite), in the order of `parameters`.
    MultivariateNormal { parameters: Vec<String>, mean: Vec<f64>, covariance: Vec<Vec<f64>> },
    /// A fit of an earlier run's posterior samples (its run directory `run`, relative to the
    /// configuration), over `parameters` (default: all of that run's). The fitted density is
    /// over all of R^d, normalised as it is: not cut to the earlier prior's support.
    FromRun {
        run: PathBuf,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        parameters: Option<Vec<String>>,
        /// `gaussian` (default) or `mixture`.
        #[serde(default)]
        fit: RunFit,
        /// Mixture components (default 2); only with `fit = "mixture"`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        components: Option<usize>,
    },
}

/// The prior of a problem from its `[prior.*]` tables, over `names` (in that order): the
/// [`ProductPrior`] of one-dimensional families when there is no joint table (draw for draw
/// as before), else a [`BlockPrior`].
pub fn build_prior(
    tables: &BTreeMap<String, PriorTable>,
    names: &[String],
    ctx: &BuildContext,
) -> Result<Box<dyn Prior>, Error> {
    if tables.values().all(|t| matches!(t, PriorTable::Univariate(_))) {
        let uni = tables.iter().filter_map(|(k, t)| match t {
            PriorTable::Univariate(u) => Some((k.clone(), u.clone())),
            PriorTable::Joint(_) => None,
        });
        return Ok(Box::new(ProductPrior::from_tables(&uni.collect(), names)?));
    }
    let pieces = tables.iter().map(|(k, t)| piece(k, t, names, ctx)).collect::<Result<Vec<_>, _>>()?;
    Ok(Box::new(BlockPrior::new(names, pieces)?))
}

/// The block of one table, with the parameters it covers (all of them parameters of `names`).
fn piece(key: &str, table: &PriorTable, names: &[String], ctx: &BuildContext) -> Result<Piece, Error> {
    let err = |reason: String| Error::config(format!("prior.{key}"), reason);
    let (params, block) = match table {
        PriorTable::Univariate(u) => {
            if !names.iter().any(|n| n == key) {
                return Err(err(format!("no parameter of this name; the parameters are: {}", names.join(", "))));
            }
            u.validate(key)?;
            (vec![key.to_string()], Block::Univariate(u.clone()))
        }
        PriorTable::Joint(j) => {
            check_listed(j.listed().unwrap_or_default(), names).map_err(err)?;
            joint_block(j, ctx).map_err(err)?
        }
    };
    match (check_listed(&params, names), table) {
        // All of an earlier run's parameters, none listed: say what the run holds.
        (Err(reason), PriorTable::Joint(JointPrior::FromRun { run, parameters: None, .. })) => {
            return Err(err(format!(
                "run {} holds parameters {} (all taken, as `parameters` is not given): {reason}",
                run.display(),
                params.join(", ")
            )));
        }
        (checked, _) => checked.map_err(err)?,
    }
    Ok(Piece { key: key.to_string(), params, block })
}

/// Refused unless the names listed by a joint table are distinct parameters of the problem.
fn check_listed(listed: &[String], names: &[String]) -> Result<(), String> {
    if let Some(p) = listed.iter().find(|p| !names.contains(p)) {
        return Err(format!("`{p}` is not a parameter of the problem; its parameters are: {}", names.join(", ")));
    }
    match listed.iter().enumerate().find(|(i, p)| listed[..*i].contains(p)) {
        Some((_, p)) => Err(format!("`{p}` is listed twice")),
        None => Ok(()),
    }
}

impl JointPrior {
    /// The parameters the table lists (`None`: all of an earlier run's).
    pub fn listed(&self) -> Option<&[String]> {
        match self {
            JointPrior::MultivariateNormal { parameters, .. } => Some(parameters),
            JointPrior::FromRun { parameters, .. } => parameters.as_deref(),
        }
    }
}

/// A joint table's parameters and block, or why it is refused.
fn joint_block(j: &JointPrior, ctx: &BuildContext) -> Result<(Vec<String>, Block), String> {
    match j {
        JointPrior::MultivariateNormal { parameters, mean, covariance } => {
            Ok((parameters.clone(), Block::Normal(mvn::from_table(parameters, mean, covariance)?)))
        }
        JointPrior::FromRun { run, parameters, fit, components } => {
            from_run::build(run, parameters.as_deref(), *fit, *components, ctx)
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::rng::stream;
    use rand_distr::Distribution;

    /// ln N(x; m, cov) in 2-D by the closed form (σ1, σ2, ρ), independent of the Cholesky code.
    pub(super) fn normal2(x: [f64; 2], m: [f64; 2], cov: [[f64; 2]; 2]) -> f64 {
        let (s1, s2) = (cov[0][0].sqrt(), cov[1][1].sqrt());
        let rho = cov[0][1] / (s1 * s2);
        let (z1, z2) = ((x[0] - m[0]) / s1, (x[1] - m[1]) / s2);
        let q = (z1 * z1 - 2.0 * rho * z1 * z2 + z2 * z2) / (1.0 - rho * rho);
        -(2.0 * std::f64::consts::PI * s1 * s2 * (1.0 - rho * rho).sqrt()).ln() - 0.5 * q
    }

    pub(super) fn names(n: &[&str]) -> Vec<String> {
        n.iter().map(|s| s.to_string()).collect()
    }

    /// The `[prior.*]` tables of a TOML text.
    pub(super) fn tables(text: &str) -> BTreeMap<String, PriorTable> {
        #[derive(Deserialize)]
        struct Config {
            prior: BTreeMap<String, PriorTable>,
        }
        toml::from_str::<Config>(text).unwrap().prior
    }

    fn build(text: &str, params: &[&str]) -> Result<Box<dyn Prior>, Error> {
        build_prior(&tables(text), &names(params), &BuildContext::new("."))
    }

    fn refusal(text: &str, params: &[&str]) -> String {
        build(text, params).unwrap_err().to_string()
    }

    const MIXED: &str = r#"
        [prior.ca]
        type = "multivariate_normal"
        parameters = ["c", "a"]
        mean = [10.0, -5.0]
        covariance = [[1.0, 0.5], [0.5, 2.0]]
        [prior.b]
        type = "normal"
        mean = 0.5
        sd = 3.0
    "#;

    /// [a, b, c] with an MVN over [c, a] and a normal on b: ln_pdf is the sum of the two,
    /// and a draw is the MVN's (c, a) first (its first coordinate, a, comes first), then b.
    #[test]
    fn joint_and_univariate_blocks_mix() {
        let p = build(MIXED, &["a", "b", "c"]).unwrap();
        let (m, cov) = ([10.0, -5.0], [[1.0, 0.5], [0.5, 2.0]]);
        let x = [-4.0, 1.5, 11.0];
        let b = Univariate::Normal { mean: 0.5, sd: 3.0 };
        let want = normal2([x[2], x[0]], m, cov)
            + (-0.5 * (1.0f64 / 3.0).powi(2) - (3.0 * (2.0 * std::f64::consts::PI).sqrt()).ln());
        assert!((p.ln_pdf(&x) - want).abs() < 1e-12, "{} vs {want}", p.ln_pdf(&x));
        assert!((b.ln_pdf(1.5) - (want - normal2([x[2], x[0]], m, cov))).abs() < 1e-12);
        // The first draw by hand: z1, z2 for (c, a) = mean + L z, then b.
        let mut rng = stream(9, 0, 0);
        let (z1, z2): (f64, f64) =
            (rand_distr::StandardNormal.sample(&mut rng), rand_distr::StandardNormal.sample(&mut rng));
        let (l21, l22) = (0.5, (2.0f64 - 0.25).sqrt());
        let want = [-5.0 + l21 * z1 + l22 * z2, b.sample(&mut rng), 10.0 + z1];
        let got = p.sample(&mut stream(9, 0, 0));
        assert!(got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-12), "{got:?} vs {want:?}");
        // Draws' means in the right coordinates.
        let mut rng = stream(10, 0, 0);
        let n = 4000;
        let draws: Vec<Vec<f64>> = (0..n).map(|_| p.sample(&mut rng)).collect();
        for (i, (mu, sd)) in [(-5.0, 2f64.sqrt()), (0.5, 3.0), (10.0, 1.0)].into_iter().enumerate() {
            let mean = draws.iter().map(|d| d[i]).sum::<f64>() / n as f64;
            assert!((mean - mu).abs() < 4.0 * sd / (n as f64).sqrt(), "coordinate {i}: {mean} vs {mu}");
        }
        assert!(p.in_support(&x) && !p.in_support(&[f64::NAN, 0.0, 0.0]));
    }

    /// `offending`: the first coordinate whose block gives no finite density.
    #[test]
    fn offending_names_the_first_coordinate_of_a_bad_block() {
        let text = MIXED.replace(
            "type = \"normal\"\n        mean = 0.5\n        sd = 3.0",
            "type = \"uniform\"\nlow = 0.0\nhigh = 1.0",
        );
        let p = build(&text, &["a", "b", "c"]).unwrap();
        assert_eq!(p.offending(&[0.0, 0.5, 0.0]), None);
        assert_eq!(p.offending(&[0.0, 2.0, 0.0]), Some(1));
        assert_eq!(p.offending(&[0.0, 2.0, f64::INFINITY]), Some(0));
        assert_eq!(p.offending(&[f64::NAN, 0.5, 0.0]), Some(0));
    }

    /// With only one-dimensional tables, the prior is the ProductPrior: same draws, same
    /// density; a BlockPrior of the same factors draws the same too.
    #[test]
    fn univariate_tables_give_the_product_prior() {
        let text = r#"
            [prior.b]
            type = "uniform"
            low = 0.0
            high = 2.0
            [prior.a]
            type = "normal"
            mean = 1.0
            sd = 0.5
            [prior.c]
            type = "gamma"
            shape = 2.0
            rate = 1.0
        "#;
        let params = names(&["c", "a", "b"]);
        let t = tables(text);
        let uni: BTreeMap<String, Univariate> = t
            .iter()
            .map(|(k, v)| match v {
                PriorTable::Univariate(u) => (k.clone(), u.clone()),
                PriorTable::Joint(_) => unreachable!(),
            })
            .collect();
        let product = ProductPrior::from_tables(&uni, &params).unwrap();
        let built = build_prior(&t, &params, &BuildContext::new(".")).unwrap();
        let pieces = t.iter().map(|(k, v)| piece(k, v, &params, &BuildContext::new(".")).unwrap()).collect();
        let blocks = BlockPrior::new(&params, pieces).unwrap();
        let (mut r1, mut r2, mut r3) = (stream(4, 1, 2), stream(4, 1, 2), stream(4, 1, 2));
        for _ in 0..100 {
            let x = product.sample(&mut r1);
            assert_eq!(built.sample(&mut r2), x);
            assert_eq!(blocks.sample(&mut r3), x);
            assert_eq!(built.ln_pdf(&x).to_bits(), product.ln_pdf(&x).to_bits());
            assert!((blocks.ln_pdf(&x) - product.ln_pdf(&x)).abs() < 1e-12);
        }
        let e = refusal(&text.replace("[prior.c]", "[prior.d]"), &["c", "a", "b"]);
        assert!(e.contains("prior.d") && e.contains("no parameter of this name"), "{e}");
    }

    fn mvn(params: &str, mean: &str, cov: &str) -> String {
        format!("[prior.j]\ntype = \"multivariate_normal\"\nparameters = {params}\nmean = {mean}\ncovariance = {cov}\n")
    }

    /// Every refusal, each naming its table and what is wrong.
    #[test]
    fn bad_joint_tables_are_refused() {
        let ab = r#"["a", "b"]"#;
        let good = "[[1.0, 0.2], [0.2, 1.0]]";
        let cases: Vec<(String, &[&str], &str)> = vec![
            (
                mvn(ab, "[0.0, 0.0]", "[[1.0, 0.2], [0.3, 1.0]]"),
                &["a", "b"],
                "covariance is not symmetric: entry (a, b) = 0.2 but (b, a) = 0.3",
            ),
            (
                mvn(ab, "[0.0, 0.0]", "[[1.0, 1.5], [1.5, 1.0]]"),
                &["a", "b"],
                "covariance is not positive definite: its smallest eigenvalue is -0.5",
            ),
            (
                mvn(ab, "[0.0, 0.0]", "[[1.0, 1.0], [1.0, 1.0]]"),
                &["a", "b"],
                "not positive definite: its smallest eigenvalue is 0",
            ),
            (mvn(ab, "[0.0]", good), &["a", "b"], "`mean` has 1 entries for the 2 parameters a, b"),
            (mvn(ab, "[0.0, 0.0]", "[[1.0, 0.2]]"), &["a", "b"], "`covariance` has 1 rows for the 2 parameters a, b"),
            (
                mvn(ab, "[0.0, 0.0]", "[[1.0, 0.2], [0.2]]"),
                &["a", "b"],
                "`covariance` row 2 (`b`) has 1 entries, not 2",
            ),
            (mvn(ab, "[0.0, inf]", good), &["a", "b"], "the mean of `b` is not finite: inf"),
            (
                mvn(ab, "[0.0, 0.0]", "[[1.0, nan], [0.2, 1.0]]"),
                &["a", "b"],
                "covariance entry (a, b) is not finite: NaN",
            ),
            (mvn("[]", "[]", "[]"), &["a"], "lists no parameter"),
            (
                mvn(r#"["a", "z"]"#, "[0.0, 0.0]", good),
                &["a", "b"],
                "`z` is not a parameter of the problem; its parameters are: a, b",
            ),
            (mvn(r#"["a", "a"]"#, "[0.0, 0.0]", good), &["a"], "`a` is listed twice"),
            (mvn(ab, "[0.0, 0.0]", good), &["a", "b", "c"], "`prior.c`: no prior for `c`"),
            (
                mvn(ab, "[0.0, 0.0]", good) + "[prior.b]\ntype = \"normal\"\nmean = 0.0\nsd = 1.0\n",
                &["a", "b"],
                "`prior.j`: `b` has two priors: [prior.b] and [prior.j]",
            ),
            (
                mvn(ab, "[0.0, 0.0]", good) + &mvn(ab, "[0.0, 0.0]", good).replace("prior.j", "prior.k"),
                &["a", "b"],
                "`prior.k`: `a` has two priors: [prior.j] and [prior.k]",
            ),
            (
                mvn(ab, "[0.0, 0.0]", good) + "[prior.q]\ntype = \"normal\"\nmean = 0.0\nsd = 1.0\n",
                &["a", "b"],
                "`prior.q`: no parameter of this name; the parameters are: a, b",
            ),
        ];
        for (text, params, want) in cases {
            let e = refusal(&text, params);
            assert!(e.contains(want), "{text}\n{e}\nshould contain: {want}");
            assert!(e.starts_with("`prior.") && !e.contains('\n'), "{e}");
        }
    }
}
