//! The parts of `hilbo study` about priors from earlier subjects (the
//! earlier sessions, the members' priors, the mismatched and inverted
//! kinds) and the paired contrasts across budgets.

use super::*;

/// A paired difference between two cells of a study.
#[derive(Debug, Clone, Serialize)]
pub struct Contrast {
    /// The first configuration and its budget (min).
    pub a: (String, f64),
    /// The second configuration and its budget (min).
    pub b: (String, f64),
    /// The shares of `a` minus those of `b`, member by member (fractions).
    pub difference: Option<Described>,
}

/// `A@8-B@16` as `((A, 8), (B, 16))`; labels may contain `-`.
pub(super) fn parse_contrast(text: &str) -> anyhow::Result<((String, f64), (String, f64))> {
    let cell = |t: &str| -> Option<(String, f64)> {
        let (label, budget) = t.rsplit_once('@')?;
        let b: f64 = budget.parse().ok()?;
        (!label.is_empty()).then(|| (label.to_string(), b))
    };
    for (i, _) in text.match_indices('-') {
        if let (Some(a), Some(b)) = (cell(&text[..i]), cell(&text[i + 1..])) {
            return Ok((a, b));
        }
    }
    bail!("--contrast {text}: expected LABEL@MINUTES-LABEL@MINUTES, e.g. prior@8-default@16")
}

/// `config` checked with its `[prior]` set aside (a study fits the prior
/// per member), after the `[prior]` weight fields alone.
pub(super) fn check_without_prior(
    config: &ExperimentConfig,
) -> anyhow::Result<hilbo_lab::config::CheckedExperiment> {
    let mut plain = config.clone();
    if let Some(p) = plain.prior.take() {
        p.settings(0)?;
        if plain.mcmc {
            bail!("mcmc = true with a [prior] is refused (the MCMC proposals do not use it)");
        }
    }
    Ok(plain.check()?)
}

/// The earlier subjects of member `index`'s prior: `n` members of the other
/// half, `index + 1, index + 3, ...` (mod the population size).
pub(super) fn prior_members(index: usize, n: usize) -> Vec<usize> {
    (0..n)
        .map(|k| (index + 1 + 2 * k) % POPULATION_SIZE)
        .collect()
}

/// An earlier subject's finished session: the default configuration for
/// `budget` minutes on `member`, its told evaluations.
pub(super) fn earlier_session(
    member: &Member,
    budget: f64,
    label: &str,
) -> anyhow::Result<PriorSubject> {
    let config = session_config(&ExperimentConfig::default(), member, budget);
    let search = config.clone().check()?.search_space().clone();
    let options = RunOptions {
        speed: Speed::Max,
        journal: None,
        subject: Some(subject_of(member)),
        ..RunOptions::default()
    };
    let mut finished = Evaluations::default();
    run_virtual(config, &options, None, &mut finished)
        .with_context(|| format!("earlier session of {label}"))?;
    hilbo_lab::prior::subject_from_records(label, &finished.0, &search).map_err(anyhow::Error::msg)
}

/// Where the earlier subjects of a configuration's prior come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub(super) enum PriorKind {
    /// Members of the population's other half.
    Matched,
    /// Members of the mismatched population.
    Mismatched,
    /// The matched subjects' landscapes upside down.
    Inverted,
}

pub(super) fn prior_kind(args: &Args, label: &str) -> PriorKind {
    if args.mismatched_prior.iter().any(|l| l == label) {
        PriorKind::Mismatched
    } else if args.inverted_prior.iter().any(|l| l == label) {
        PriorKind::Inverted
    } else {
        PriorKind::Matched
    }
}

/// `s` with every estimate's deviation from the subject's mean negated.
pub(super) fn inverted(s: &PriorSubject) -> PriorSubject {
    let mean = s.mean.iter().sum::<f64>() / s.mean.len().max(1) as f64;
    PriorSubject {
        mean: s.mean.iter().map(|y| 2.0 * mean - y).collect(),
        ..s.clone()
    }
}

/// The priors of every member for the configurations with `[prior]`:
/// `(kind, member index) -> prior` (default weight settings; a
/// configuration's own are set per session).
pub(super) fn member_priors(
    args: &Args,
    variants: &[Variant],
    members: &[&Member],
    population: &Population,
    space: &Space,
    pool: &rayon::ThreadPool,
) -> anyhow::Result<std::collections::HashMap<(PriorKind, usize), PopulationPrior>> {
    let with_prior: Vec<&Variant> = variants
        .iter()
        .filter(|v| matches!(&v.protocol, Protocol::Engine(c) if c.prior.is_some()))
        .collect();
    for l in args.mismatched_prior.iter().chain(&args.inverted_prior) {
        if !with_prior.iter().any(|v| &v.label == l) {
            bail!(
                "--mismatched-prior / --inverted-prior {l}: no configuration with a [prior] is labelled so"
            );
        }
    }
    let mut kinds: Vec<PriorKind> = with_prior
        .iter()
        .map(|v| prior_kind(args, &v.label))
        .collect();
    kinds.sort();
    kinds.dedup();
    if kinds.is_empty() {
        return Ok(Default::default());
    }
    if !(1..=20).contains(&args.prior_subjects) {
        bail!("--prior-subjects must be in 1..=20");
    }
    if !(args.prior_budget.is_finite() && args.prior_budget > 0.0 && args.prior_budget <= 600.0) {
        bail!("--prior-budget must be minutes in (0, 600]");
    }
    let mismatched = if kinds.contains(&PriorKind::Mismatched) {
        Some(Population::mismatched(space)?)
    } else {
        None
    };
    // Earlier sessions: (from the mismatched population, index).
    let mut sources = std::collections::BTreeSet::new();
    for m in members {
        for i in prior_members(m.index, args.prior_subjects) {
            for k in &kinds {
                sources.insert((*k == PriorKind::Mismatched, i));
            }
        }
    }
    let sources: Vec<(bool, usize)> = sources.into_iter().collect();
    if !args.json {
        eprintln!(
            "hilbo study: {} earlier subjects' sessions ({} min) for the priors",
            sources.len(),
            args.prior_budget
        );
    }
    let earlier: std::collections::HashMap<(bool, usize), PriorSubject> = pool.install(|| {
        sources
            .par_iter()
            .map(|&(mm, i)| {
                let mut member = match &mismatched {
                    Some(p) if mm => p.members()[i].clone(),
                    _ => population.members()[i].clone(),
                };
                member.noise_cv *= args.noise_scale;
                let label = if mm {
                    format!("mismatched member {i}")
                } else {
                    format!("member {i}")
                };
                Ok((
                    (mm, i),
                    earlier_session(&member, args.prior_budget, &label)?,
                ))
            })
            .collect::<anyhow::Result<_>>()
    })?;
    let fits: Vec<(PriorKind, &Member)> = members
        .iter()
        .flat_map(|m| kinds.iter().map(move |k| (*k, *m)))
        .collect();
    pool.install(|| {
        fits.par_iter()
            .map(|&(kind, m)| {
                let subjects: Vec<PriorSubject> = prior_members(m.index, args.prior_subjects)
                    .into_iter()
                    .map(|i| {
                        let s = &earlier[&(kind == PriorKind::Mismatched, i)];
                        if kind == PriorKind::Inverted {
                            inverted(s)
                        } else {
                            s.clone()
                        }
                    })
                    .collect();
                let settings = PriorSettings {
                    seed: m.session_seed,
                    ..PriorSettings::default()
                };
                let prior = PopulationPrior::fit(&subjects, space.dim(), settings)
                    .with_context(|| format!("the prior of member {}", m.index))?;
                Ok(((kind, m.index), prior))
            })
            .collect::<anyhow::Result<_>>()
    })
}
