//! Calibration of the confidence and of the open-set rule ([`ConfidenceParams`]) on touches we
//! simulate ourselves, and the reliability of stated confidences (10 bins, expected
//! calibration error). Each touch is recognized twice: against its database (the answer should
//! name the touched model) and against the database without the touched model (it should be
//! unknown). The parameters are fitted on half of the touches and checked on the other half.

use std::borrow::Borrow;
use std::fmt::Write as _;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::recognition::simulate_on_model;
use crate::recognition::{ConfidenceParams, Model, Progress, Recognition, RecognizeParams, recognize_with};
use crate::touch::simulate::{ContactSpec, SimulateParams};

/// What calibration keeps of one recognition: enough to re-decide it under other parameters.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Record {
    /// Which database (a label).
    pub database: String,
    /// The touched model.
    pub truth: String,
    /// Whether the touched model was in the database searched.
    pub in_database: bool,
    /// Half-width of the simulated noise, mm.
    pub noise_mm: f64,
    /// Every searched model's fit ratio (`None`: not registered), best first.
    pub ratios: Vec<(String, Option<f64>)>,
    /// The touched model's localization error, mm, when it was searched and registered.
    pub localization_mm: Option<f64>,
    /// Seconds the recognition took.
    pub seconds: f64,
    /// Fit half (`true`) or check half.
    pub fit: bool,
}

impl Record {
    /// From a finished recognition.
    pub fn of(
        database: &str,
        truth: &str,
        in_database: bool,
        noise_mm: f64,
        r: &Recognition,
        localization_mm: Option<f64>,
        fit: bool,
    ) -> Record {
        Record {
            database: database.to_string(),
            truth: truth.to_string(),
            in_database,
            noise_mm,
            ratios: r.models.iter().map(|m| (m.name.clone(), m.fit_ratio())).collect(),
            localization_mm,
            seconds: r.seconds,
            fit,
        }
    }

    /// The answer under `params`: the named model (`None` = unknown), its confidence, and
    /// whether it is right.
    pub fn decide(&self, params: &ConfidenceParams) -> (Option<&str>, f64, bool) {
        let ratios: Vec<Option<f64>> = self.ratios.iter().map(|r| r.1).collect();
        let (post, p_unknown) = params.posterior(&ratios);
        let named = match self.ratios.first() {
            Some((name, Some(z))) if params.unknown_ratio <= 0.0 || *z <= params.unknown_ratio => Some(name.as_str()),
            _ => None,
        };
        match named {
            Some(name) => (Some(name), post[0], self.in_database && name == self.truth),
            None => (None, p_unknown, !self.in_database),
        }
    }

    /// The probability given to the truth (the touched model, or "unknown" when it was left out).
    pub fn p_truth(&self, params: &ConfidenceParams) -> f64 {
        let ratios: Vec<Option<f64>> = self.ratios.iter().map(|r| r.1).collect();
        let (post, p_unknown) = params.posterior(&ratios);
        if self.in_database { self.ratios.iter().position(|r| r.0 == self.truth).map_or(0.0, |i| post[i]) } else { p_unknown }
    }
}

/// Simulates `per_model` touches per model and noise level on every model of `db`, recognizing
/// each with and without its model; even touches go to the fit half. `on_record` sees each
/// record as it is made (progress).
#[allow(clippy::too_many_arguments)]
pub fn collect<M: Borrow<Model> + Sync>(
    label: &str,
    db: &[M],
    params: &RecognizeParams,
    sampling: &SimulateParams,
    noise_levels: &[f64],
    per_model: usize,
    seed: u64,
    on_record: &mut dyn FnMut(&Record),
) -> anyhow::Result<Vec<Record>> {
    let mut out = Vec::new();
    for (i, m) in db.iter().enumerate() {
        let model: &Model = m.borrow();
        let others: Vec<&Model> = db.iter().enumerate().filter(|(j, _)| *j != i).map(|(_, m)| m.borrow()).collect();
        for (j, &noise) in noise_levels.iter().enumerate() {
            let sim = SimulateParams { noise_mm: noise, ..*sampling };
            for k in 0..per_model {
                let s = seed.wrapping_mul(1_000_003).wrapping_add((i * 1000 + j * 100 + k) as u64);
                let mut rng = ChaCha8Rng::seed_from_u64(s);
                let (touch, truth) = simulate_on_model(model, ContactSpec::Random, &sim, s, &mut rng)
                    .map_err(|e| anyhow::anyhow!("{}: simulating touch {k}: {e}", model.name))?;
                let fit = k % 2 == 0;
                let r = recognize_with(db, &touch, params, &Progress::default()).map_err(|e| anyhow::anyhow!("{}: {e}", model.name))?;
                let loc = r
                    .model(&model.name)
                    .and_then(|m| m.best())
                    .map(|b| crate::experiment::localization_error(model, &b.contact_model, &truth.contact()));
                let rec = Record::of(label, &model.name, true, noise, &r, loc, fit);
                on_record(&rec);
                out.push(rec);
                if !others.is_empty() {
                    let r = recognize_with(&others, &touch, params, &Progress::default())
                        .map_err(|e| anyhow::anyhow!("{}: {e}", model.name))?;
                    let rec = Record::of(label, &model.name, false, noise, &r, None, fit);
                    on_record(&rec);
                    out.push(rec);
                }
            }
        }
    }
    Ok(out)
}

/// Weighted mean log loss of the truth's probability: out-of-database records are weighted so
/// that they make up `prior_unknown` of the total weight (the deployment mix the prior states).
pub fn log_loss(records: &[&Record], params: &ConfidenceParams) -> f64 {
    let n_in = records.iter().filter(|r| r.in_database).count() as f64;
    let n_out = records.len() as f64 - n_in;
    let q = params.prior_unknown.clamp(1e-6, 1.0 - 1e-6);
    let w_out = if n_out > 0.0 { q / (1.0 - q) * n_in / n_out } else { 0.0 };
    let (mut sum, mut wsum) = (0.0, 0.0);
    for r in records {
        let w = if r.in_database { 1.0 } else { w_out };
        sum -= w * r.p_truth(params).max(1e-12).ln();
        wsum += w;
    }
    sum / wsum.max(1e-300)
}

/// Fits the error model's five parameters by coordinate descent on [`log_loss`] (golden
/// section per parameter within a bracket), keeping `prior_unknown`, `unknown_ratio` and the
/// precision as given.
pub fn fit(records: &[&Record], start: &ConfidenceParams) -> ConfidenceParams {
    type Field = fn(&mut ConfidenceParams) -> &mut f64;
    let fields: [(Field, f64, f64); 5] = [
        (|p| &mut p.right_log_mean, -0.5, 0.5),
        (|p| &mut p.right_log_sd, 0.02, 1.0),
        (|p| &mut p.search_miss, 1e-4, 0.5),
        (|p| &mut p.wrong_log_mean, 0.0, 3.0),
        (|p| &mut p.wrong_log_sd, 0.05, 2.0),
    ];
    let mut p = *start;
    for _round in 0..8 {
        for (field, lo, hi) in fields {
            let loss = |x: f64| {
                let mut q = p;
                *field(&mut q) = x;
                log_loss(records, &q)
            };
            let (mut a, mut b) = (lo, hi);
            let g = 0.5 * (5f64.sqrt() - 1.0);
            let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
            let (mut fc, mut fd) = (loss(c), loss(d));
            for _ in 0..40 {
                if fc < fd {
                    (b, d, fd) = (d, c, fc);
                    c = b - g * (b - a);
                    fc = loss(c);
                } else {
                    (a, c, fc) = (c, d, fd);
                    d = a + g * (b - a);
                    fd = loss(d);
                }
            }
            let x = 0.5 * (a + b);
            if loss(x) < log_loss(records, &p) {
                *field(&mut p) = x;
            }
        }
    }
    p
}

/// The open-set threshold that maximizes the rate of right answers among in-database touches
/// plus the rate of unknown answers among left-out ones, on a grid from 1.05 to 6 in steps of
/// 0.05; where several thresholds tie, the median of them (the middle of the plateau).
pub fn choose_unknown_ratio(records: &[&Record], params: &ConfidenceParams) -> (f64, Vec<(f64, f64, f64)>) {
    let curve: Vec<(f64, f64, f64)> = (0..=99)
        .map(|i| {
            let t = 1.05 + 0.05 * i as f64;
            let (rin, rout) = rates(records, &ConfidenceParams { unknown_ratio: t, ..*params });
            (t, rin, rout)
        })
        .collect();
    let best = curve.iter().map(|c| c.1 + c.2).fold(f64::NEG_INFINITY, f64::max);
    let at_best: Vec<f64> = curve.iter().filter(|c| c.1 + c.2 >= best - 1e-12).map(|c| c.0).collect();
    (at_best[at_best.len() / 2], curve)
}

/// Right answers among in-database records, unknown answers among left-out ones.
pub fn rates(records: &[&Record], params: &ConfidenceParams) -> (f64, f64) {
    let (mut n_in, mut ok_in, mut n_out, mut ok_out) = (0usize, 0usize, 0usize, 0usize);
    for r in records {
        let (_, _, right) = r.decide(params);
        if r.in_database {
            n_in += 1;
            ok_in += usize::from(right);
        } else {
            n_out += 1;
            ok_out += usize::from(right);
        }
    }
    (ok_in as f64 / n_in.max(1) as f64, ok_out as f64 / n_out.max(1) as f64)
}

/// One bin of a reliability table.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Bin {
    /// Answers whose confidence fell in the bin.
    pub count: usize,
    /// Their mean stated confidence.
    pub mean_confidence: f64,
    /// The fraction of them that were right.
    pub rate: f64,
}

/// Stated confidence against the measured rate of right answers, in 10 equal bins of [0, 1].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Reliability {
    /// Bins `[0, 0.1)`, …, `[0.9, 1]`.
    pub bins: [Bin; 10],
    /// Expected calibration error: `Σ_b (n_b / n) |rate_b − confidence_b|`.
    pub ece: f64,
    /// Answers counted.
    pub count: usize,
}

impl Reliability {
    /// From `(confidence, right)` pairs.
    pub fn of(answers: &[(f64, bool)]) -> Reliability {
        let mut sums = [(0usize, 0.0f64, 0usize); 10];
        for &(c, ok) in answers {
            let b = ((c.clamp(0.0, 1.0) * 10.0) as usize).min(9);
            sums[b].0 += 1;
            sums[b].1 += c;
            sums[b].2 += usize::from(ok);
        }
        let n = answers.len();
        let mut rel = Reliability { count: n, ..Reliability::default() };
        for (bin, (count, csum, right)) in rel.bins.iter_mut().zip(sums) {
            if count > 0 {
                *bin = Bin { count, mean_confidence: csum / count as f64, rate: right as f64 / count as f64 };
                rel.ece += count as f64 / n as f64 * (bin.rate - bin.mean_confidence).abs();
            }
        }
        rel
    }

    /// As a Markdown table.
    pub fn markdown(&self) -> String {
        let mut md = String::from("| stated confidence | answers | mean stated | measured rate |\n|---|---:|---:|---:|\n");
        for (i, b) in self.bins.iter().enumerate() {
            let range = format!("{:.1}–{:.1}", i as f64 / 10.0, (i + 1) as f64 / 10.0);
            if b.count == 0 {
                let _ = writeln!(md, "| {range} | 0 | – | – |");
            } else {
                let _ = writeln!(md, "| {range} | {} | {:.3} | {:.3} |", b.count, b.mean_confidence, b.rate);
            }
        }
        let _ = writeln!(md, "\nExpected calibration error over {} answers: **{:.3}**.", self.count, self.ece);
        md
    }
}

/// The calibration study as Markdown: the fitted parameters, the threshold curve, and the
/// reliability of the check half (named answers, and all answers of the mixed set).
pub fn report(records: &[Record], fitted: &ConfidenceParams, curve: &[(f64, f64, f64)]) -> String {
    let check: Vec<&Record> = records.iter().filter(|r| !r.fit).collect();
    let fitset: Vec<&Record> = records.iter().filter(|r| r.fit).collect();
    let mut md = String::new();
    let _ = writeln!(
        md,
        "Fitted on {} recognitions (half the touches), checked on the other {}.\n\n\
         | parameter | value |\n|---|---:|\n\
         | unknown_ratio | {:.2} |\n| prior_unknown | {:.2} |\n| right_log_mean | {:.3} |\n| right_log_sd | {:.3} |\n\
         | search_miss | {:.4} |\n| wrong_log_mean | {:.3} |\n| wrong_log_sd | {:.3} |\n| relative_precision | {:.0e} |\n",
        fitset.len(),
        check.len(),
        fitted.unknown_ratio,
        fitted.prior_unknown,
        fitted.right_log_mean,
        fitted.right_log_sd,
        fitted.search_miss,
        fitted.wrong_log_mean,
        fitted.wrong_log_sd,
        fitted.relative_precision
    );
    let _ = writeln!(
        md,
        "Log loss of the truth's probability: {:.4} on the fit half, {:.4} on the check half.\n",
        log_loss(&fitset, fitted),
        log_loss(&check, fitted)
    );
    md += "Open-set threshold on the fit half (right answers among in-database touches, unknown answers among left-out ones):\n\n| unknown_ratio | in database: right | left out: unknown |\n|---:|---:|---:|\n";
    for &(t, rin, rout) in curve.iter().filter(|c| {
        let k = (c.0 * 100.0).round() as i64;
        k <= 300 && k % 10 == 0 || k % 50 == 0 || (c.0 - fitted.unknown_ratio).abs() < 1e-9
    }) {
        let mark = if (t - fitted.unknown_ratio).abs() < 1e-9 { " ←" } else { "" };
        let _ = writeln!(md, "| {t:.2}{mark} | {:.1}% | {:.1}% |", 100.0 * rin, 100.0 * rout);
    }
    let mut noises: Vec<f64> = records.iter().map(|r| r.noise_mm).collect();
    noises.sort_by(f64::total_cmp);
    noises.dedup();
    md += "\nCheck half, per noise level:\n\n| noise ±mm | in database: right | unknown | wrong named | left out: unknown | ECE (named) |\n|---:|---:|---:|---:|---:|---:|\n";
    for &nz in &noises {
        let set: Vec<&Record> = check.iter().copied().filter(|r| r.noise_mm == nz).collect();
        let ins: Vec<&&Record> = set.iter().filter(|r| r.in_database).collect();
        let (mut right, mut unk, mut wrong) = (0, 0, 0);
        let mut named = Vec::new();
        for r in &ins {
            match r.decide(fitted) {
                (Some(_), c, ok) => {
                    named.push((c, ok));
                    if ok { right += 1 } else { wrong += 1 }
                }
                (None, _, _) => unk += 1,
            }
        }
        let outs: Vec<&&Record> = set.iter().filter(|r| !r.in_database).collect();
        let out_unknown = outs.iter().filter(|r| r.decide(fitted).0.is_none()).count();
        let _ = writeln!(
            md,
            "| {nz} | {right}/{} | {unk} | {wrong} | {out_unknown}/{} | {:.3} |",
            ins.len(),
            outs.len(),
            Reliability::of(&named).ece
        );
    }
    let named: Vec<(f64, bool)> = check
        .iter()
        .filter(|r| r.in_database)
        .filter_map(|r| match r.decide(fitted) {
            (Some(_), c, ok) => Some((c, ok)),
            _ => None,
        })
        .collect();
    md += "\nReliability of the named answers on in-database touches (check half): the confidence is the probability that the named model is right.\n\n";
    md += &Reliability::of(&named).markdown();
    let all: Vec<(f64, bool)> = check
        .iter()
        .map(|r| {
            let (_, c, ok) = r.decide(fitted);
            (c, ok)
        })
        .collect();
    md += "\nReliability of every answer of the check half, in-database and left-out touches alike (an unknown answer is right when the model was left out; unweighted, so half the touches are of unknown objects):\n\n";
    md += &Reliability::of(&all).markdown();
    md
}

/// Records of a benchmark (`tactus bench --records`) scored under `params`: right, unknown and
/// wrong answers (and how many wrong ones name the truth among the models tied with the winner,
/// within `INDISTINGUISHABLE_FRACTION` of the floor), and the reliability of the named answers.
pub fn check_report(records: &[Record], params: &ConfidenceParams) -> String {
    let (mut right, mut unknown, mut wrong, mut hedged) = (0, 0, 0, 0);
    let mut named = Vec::new();
    for r in records {
        match r.decide(params) {
            (Some(name), c, ok) => {
                named.push((c, ok));
                if ok {
                    right += 1;
                } else {
                    wrong += 1;
                    let best = r.ratios.first().and_then(|x| x.1).unwrap_or(f64::INFINITY);
                    let tol = crate::recognition::recognize::INDISTINGUISHABLE_FRACTION;
                    let tied = r.ratios.iter().skip(1).any(|(n, z)| n == &r.truth && z.is_some_and(|z| z <= best + tol));
                    hedged += usize::from(tied && name != r.truth);
                }
            }
            (None, _, ok) => {
                unknown += 1;
                if ok {
                    right += 1;
                }
            }
        }
    }
    let n = records.len();
    let mut md = format!(
        "{n} recognitions: {right} right ({:.1}%), {unknown} unknown, {wrong} named wrong ({hedged} of them with the truth among their ties, {} confidently wrong)\n\n",
        100.0 * right as f64 / n.max(1) as f64,
        wrong - hedged
    );
    md += &Reliability::of(&named).markdown();
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(truth: &str, in_database: bool, ratios: &[(&str, Option<f64>)]) -> Record {
        Record {
            database: "t".into(),
            truth: truth.into(),
            in_database,
            noise_mm: 0.1,
            ratios: ratios.iter().map(|(n, z)| (n.to_string(), *z)).collect(),
            localization_mm: None,
            seconds: 0.0,
            fit: true,
        }
    }

    #[test]
    fn reliability_bins_and_ece() {
        let answers = [(0.95, true), (0.95, true), (0.95, false), (0.15, false), (1.0, true)];
        let r = Reliability::of(&answers);
        assert_eq!(r.count, 5);
        assert_eq!(r.bins[9].count, 4);
        assert!((r.bins[9].rate - 0.75).abs() < 1e-12);
        assert_eq!(r.bins[1].count, 1);
        // 4/5 · |0.75 − 0.9625| + 1/5 · |0 − 0.15|
        assert!((r.ece - (0.8 * 0.2125 + 0.2 * 0.15)).abs() < 1e-12, "{}", r.ece);
    }

    #[test]
    fn decisions_follow_the_threshold() {
        let p = ConfidenceParams::default();
        let good = record("a", true, &[("a", Some(1.0)), ("b", Some(4.0))]);
        assert_eq!(good.decide(&p).0, Some("a"));
        assert!(good.decide(&p).2);
        let out = record("a", false, &[("b", Some(3.0)), ("c", Some(5.0))]);
        let (named, c, right) = out.decide(&p);
        assert_eq!(named, None);
        assert!(right && c > 0.5, "{c}");
        let wrong = record("a", true, &[("b", Some(1.1)), ("a", Some(1.2))]);
        assert_eq!(wrong.decide(&p), (Some("b"), wrong.decide(&p).1, false));
    }

    #[test]
    fn fitting_lowers_the_loss_and_separates_right_from_wrong() {
        // Right models near 1, wrong ones near e^1.2, unknown touches with nothing near 1.
        let mut recs = Vec::new();
        for i in 0..60 {
            let j = (i % 7) as f64 / 7.0 - 0.5;
            recs.push(record("a", true, &[("a", Some(1.0 + 0.1 * j)), ("b", Some(3.3 + j)), ("c", Some(4.0 + j))]));
            recs.push(record("a", false, &[("b", Some(3.3 + j)), ("c", Some(4.0 + j))]));
        }
        let refs: Vec<&Record> = recs.iter().collect();
        let start = ConfidenceParams { right_log_sd: 0.8, wrong_log_mean: 0.3, ..ConfidenceParams::default() };
        let fitted = fit(&refs, &start);
        assert!(log_loss(&refs, &fitted) < 0.5 * log_loss(&refs, &start));
        assert!(fitted.wrong_log_mean > 0.8, "{fitted:?}");
        let (t, _) = choose_unknown_ratio(&refs, &fitted);
        assert!(t > 1.05 && t < 2.9, "threshold between the right and the wrong fits: {t}");
        assert_eq!(rates(&refs, &ConfidenceParams { unknown_ratio: t, ..fitted }), (1.0, 1.0));
    }
}
