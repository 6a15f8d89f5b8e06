//! `tactus bench`: recognition on a folder of touches with truth files (such as the public
//! benchmark), scored as top-1, localization error and time per touch.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::params::ParamArgs;
use crate::experiment::median_p90;
use crate::recognition::{Model, Progress, RecognizeParams, ResultMemory, recognize_with};
use crate::touch::{Touch, Truth};

/// Arguments of `tactus bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Models (files or folders).
    #[arg(long, num_args = 1.., required = true)]
    pub models: Vec<PathBuf>,
    /// Folder of touch files; each needs a truth file (`NAME.truth.json` beside it or in `../truth/`).
    #[arg(long, required_unless_present = "sets", conflicts_with = "sets")]
    pub touches: Option<PathBuf>,
    /// Folder of touch sets instead (`NAME/t0.json, t1.json, …, truth.json`: touches on one
    /// still object): each set is recognized jointly after 1, 2, … touches (`--same-object`).
    #[arg(long)]
    pub sets: Option<PathBuf>,
    /// At most this many touches (sorted by name), 0 = all.
    #[arg(long, default_value_t = 0)]
    pub limit: usize,
    /// Print one line per touch.
    #[arg(long)]
    pub verbose: bool,
    /// Also write a Rerun recording of every recognition (to measure the logging's cost).
    #[arg(long)]
    pub rrd: Option<PathBuf>,
    /// Recognize each touch against the database without its own model (every answer should
    /// then be unknown).
    #[arg(long)]
    pub leave_one_out: bool,
    /// Also write each recognition's fit ratios as calibration records (JSON lines), so that
    /// `tactus experiment calibrate --check FILE` can score them under other parameters.
    #[arg(long)]
    pub records: Option<PathBuf>,
    /// Print the summary as one JSON object (counts, rates, seconds, stage split, peak memory,
    /// and one entry per touch) instead of the Markdown tables.
    #[arg(long)]
    pub json: bool,
    /// Build every model's query structures (the triangles' BVHs, the local bounds, and the height
    /// rings where `--ring-box-scale` chooses the first pass by them) after
    /// loading and before the first touch, timed apart (`warm_seconds`): the touches' times are
    /// then those of a warmed-up server, not of first queries building them (with `--touches`
    /// alone: the sets and the ablation do not report it).
    #[arg(long, conflicts_with_all = ["sets", "ablate"])]
    pub warm: bool,
    /// With `--sets`: also run each set from its first touch on with touches where
    /// `tactus propose` says, simulated on the truth's object and pose with this noise (mm),
    /// beside the set's own random touches.
    #[arg(long)]
    pub proposed_noise: Option<f64>,
    /// Instead of scoring: recognize every touch once per speed-up switched off on its own
    /// (the nearest-vertex grid, the bounded distance sums, the k1-ordered lookup, its grid
    /// thinning, its order in growing prefixes, the budgeted lookup nearest first across the
    /// models, the refinement's reused projections, the farthest-first bounded sums, the capped
    /// far queries, the screening's nearest-vertex lower bounds, the scan's shared bound, the candidates spread over the cores, a lifted budget continuing
    /// from the budgeted pass), once with all off and once with all on, in one run, and print
    /// each variant's time per touch, distance queries, the ratio to all-on and whether the
    /// answers stayed the same.
    #[arg(long, conflicts_with_all = ["sets", "json", "rrd", "records", "leave_one_out"])]
    pub ablate: bool,
    /// With `--ablate`: run only the variants whose name contains one of these texts (and
    /// "all on"), e.g. `--only "bounded sums"`: a slow touch set then costs two or three runs
    /// per touch, not fifteen.
    #[arg(long, requires = "ablate", num_args = 1..)]
    pub only: Vec<String>,
    /// Recognition parameters.
    #[command(flatten)]
    pub params: ParamArgs,
}

/// The value of `key` in a `key: value` file of `/proc` (`None` where there is no such file,
/// key or value).
fn proc_field(file: &str, key: &str) -> Option<String> {
    let text = std::fs::read_to_string(file).ok()?;
    let line = text.lines().find(|l| l.split(':').next().is_some_and(|k| k.trim() == key))?;
    Some(line.split_once(':')?.1.trim().to_string()).filter(|v| !v.is_empty())
}

/// A `/proc` field given in kB (`VmHWM: 1234 kB`), in MB.
fn proc_mb(file: &str, key: &str) -> Option<f64> {
    let kb: f64 = proc_field(file, key)?.split_whitespace().next()?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Peak resident memory of this process so far, MB (`VmHWM` of `/proc/self/status`; `None`
/// where there is no such file).
pub fn peak_resident_mb() -> Option<f64> {
    proc_mb("/proc/self/status", "VmHWM")
}

/// What ran a benchmark, so that its seconds can be compared only with seconds measured on
/// the same: the processor's model and the memory (Linux, from `/proc/cpuinfo` and
/// `/proc/meminfo`; `null` elsewhere), the cores the process may use and rayon's threads,
/// and the build (the crate's version, whether debug assertions are on, i.e. the `dev` and
/// `test` profiles, and the features `gui` and `rerun`).
pub fn machine() -> serde_json::Value {
    let memory_mb = proc_mb("/proc/meminfo", "MemTotal").map(f64::round);
    serde_json::json!({
        "cpu": proc_field("/proc/cpuinfo", "model name"),
        "cores": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "threads": rayon::current_num_threads(),
        "memory_mb": memory_mb,
        "build": {
            "version": env!("CARGO_PKG_VERSION"),
            "debug_assertions": cfg!(debug_assertions),
            "gui": cfg!(feature = "gui"),
            "rerun": cfg!(feature = "rerun"),
        },
    })
}

/// [`machine`] in one line of text.
fn machine_text(m: &serde_json::Value) -> String {
    let b = &m["build"];
    let features: Vec<&str> = ["gui", "rerun"].into_iter().filter(|f| b[*f] == true).collect();
    format!(
        "{}, {} core{} ({} thread{}), {}; tactus {} {}, features: {}",
        m["cpu"].as_str().unwrap_or("processor unknown"),
        m["cores"],
        if m["cores"] == 1 { "" } else { "s" },
        m["threads"],
        if m["threads"] == 1 { "" } else { "s" },
        m["memory_mb"].as_f64().map_or("memory unknown".to_string(), |mb| format!("{mb:.0} MB")),
        b["version"].as_str().unwrap_or("?"),
        if b["debug_assertions"] == true { "with debug assertions (the dev or test profile)" } else { "without debug assertions" },
        if features.is_empty() { "none".to_string() } else { features.join(" ") },
    )
}

/// Where a recognition's time and distance queries went, summed over the models (the models
/// run in parallel, so the seconds are thread-seconds and may add up to more than the wall
/// time).
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct StageSplit {
    /// Curvature lookups, s.
    pub lookup_s: f64,
    /// Screening of the candidates, s.
    pub screening_s: f64,
    /// Local searches, s.
    pub search_s: f64,
    /// Distance queries of the screening.
    pub screening_queries: u64,
    /// Distance queries of the local searches.
    pub search_queries: u64,
}

impl StageSplit {
    /// The split of one recognition.
    pub fn of(r: &crate::recognition::Recognition) -> StageSplit {
        let mut s = StageSplit::default();
        for m in &r.models {
            s.lookup_s += m.lookup_secs;
            s.screening_s += m.screening_secs;
            s.search_s += m.search_secs;
            s.screening_queries += m.all_screening_evaluations();
            s.search_queries += m.evaluations().saturating_sub(m.all_screening_evaluations());
        }
        s
    }

    fn add(&mut self, o: &StageSplit) {
        self.lookup_s += o.lookup_s;
        self.screening_s += o.screening_s;
        self.search_s += o.search_s;
        self.screening_queries += o.screening_queries;
        self.search_queries += o.search_queries;
    }
}

/// Wilson 95% interval of a proportion.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n, z) = (k as f64, n as f64, 1.96f64);
    let p = k / n;
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * ((p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt()) / d;
    (c - h, c + h)
}

/// Runs `tactus bench`.
pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let params = args.params.apply(RecognizeParams::default())?;
    let t_load = std::time::Instant::now();
    let models = super::recognize::load_database(&args.models, &args.params.table_params(), true)?;
    let load_secs = t_load.elapsed().as_secs_f64();
    let warm_secs = args.warm.then(|| {
        use rayon::prelude::*;
        let t = std::time::Instant::now();
        models.par_iter().for_each(|m| {
            m.prepare_queries();
            // The height rings too, where the first pass is chosen by them.
            if params.screen.ring_box_scale > 0.0 && params.screen.budget > 0 {
                m.rings();
            }
        });
        t.elapsed().as_secs_f64()
    });
    if let Some(sets) = &args.sets {
        return run_sets(&args, sets, &models, &params);
    }
    let mut files = touch_files(&args.touches.clone().unwrap_or_default())?;
    if args.limit > 0 {
        files.truncate(args.limit);
    }
    if args.ablate {
        return run_ablation(&files, &models, &params, load_secs, &args.only);
    }
    let mut logger = crate::rerun_log::Logger::from_args(args.rrd.as_deref(), None, "tactus bench")?;
    logger.log_models(&models);
    // Every truth read and checked against the database before the first recognition: a truth
    // naming a model it lacks stops the run at once, not after the touches before it.
    for f in &files {
        if let Some(truth_path) = Truth::path_for(f).into_iter().find(|p| p.exists()) {
            refuse_absent_model(&truth_path, &Truth::read(&truth_path)?.model, &models, args.leave_one_out)?;
        }
    }
    let t_all = std::time::Instant::now();
    let (mut ok, mut within5) = (0, 0);
    let (mut locs, mut secs) = (Vec::new(), Vec::new());
    let mut misses = Vec::new();
    // Right answers that flagged their location as not determined; the others' errors.
    let (mut flagged, mut unflagged_locs) = (0, Vec::new());
    let (mut tied, mut tied_wrong) = (0, 0);
    // Unknown answers; wrong named answers and those of them naming the truth among their ties.
    let (mut unknown, mut wrong, mut wrong_hedged) = (0, 0, 0);
    let mut named_answers: Vec<(f64, bool)> = Vec::new();
    let mut records = String::new();
    let mut stages = StageSplit::default();
    // The most a recognition's results held at once (the touch of the largest), by part.
    let mut largest_result = ResultMemory::default();
    let mut per_touch: Vec<serde_json::Value> = Vec::new();
    for f in &files {
        let touch = Touch::read(f)?;
        let (_, truth) = truth_of(f)?;
        let db: Vec<&Model> = models.iter().filter(|m| !(args.leave_one_out && m.name == truth.model)).collect();
        anyhow::ensure!(!db.is_empty(), "{}: leaving {} out leaves no model", f.display(), truth.model);
        let r = recognize_with(&db, &touch, &params, &Progress::default()).with_context(|| f.display().to_string())?;
        logger.log_recognition(secs.len(), &touch, &models, &r);
        secs.push(r.seconds);
        let split = StageSplit::of(&r);
        stages.add(&split);
        let held = r.memory();
        if held.total() > largest_result.total() {
            largest_result = held;
        }
        let correct = if args.leave_one_out { r.recognized.is_none() } else { r.recognized.as_deref() == Some(truth.model.as_str()) };
        match &r.recognized {
            None => unknown += 1,
            Some(name) => {
                named_answers.push((r.confidence, name == &truth.model));
                if name != &truth.model {
                    wrong += 1;
                    wrong_hedged += usize::from(r.tied_with().contains(&truth.model.as_str()));
                }
            }
        }
        let loc = r.model(&truth.model).and_then(|m| m.best()).map(|b| (b.contact_model - truth.contact()).norm());
        if args.json {
            per_touch.push(serde_json::json!({
                "touch": f.file_name().and_then(|s| s.to_str()),
                "truth": truth.model,
                "recognized": r.recognized,
                "confidence": r.confidence,
                "fit_ratio": r.fit_ratio(),
                "whiteness": r.models.first().and_then(|m| m.whiteness),
                "spared_by_whiteness": r.spared_by_whiteness,
                "tied_with": r.tied_with(),
                "localization_mm": loc,
                "location_determined": r.location_determined(),
                "location_spread_mm": r.location_spread_mm(),
                "seconds": r.seconds,
                "scanned": r.scanned,
                "budget_lifted": r.budget_lifted,
                "lift_budget": r.lift_budget,
                "lift_unchanged": r.lift_unchanged,
                "lift_bound_mm": r.lift_bound_mm,
                "lift_cut_by_bound": r.lift_cut_by_bound,
                "lift_bound_undone": r.lift_bound_undone,
                "scan_bound_mm": r.scan_bound_mm,
                "cut_by_bound": r.cut_by_bound(),
                "widened": r.widened,
                "searches_from_screened": r.models.iter().map(|m| m.searches.iter().filter(|s| s.from_screened).count()).sum::<usize>(),
                "models_in_contention": r.models.iter().filter(|m| m.searches.iter().any(|s| s.contended)).count(),
                "search_queries_by_start": search_queries_by_start(&r),
                "averaged": r.averaged,
                "stages": split,
                "result_mb": result_mb(&held),
            }));
        }
        let is_tied = !r.tied_with().is_empty();
        tied += usize::from(is_tied);
        tied_wrong += usize::from(is_tied && !correct);
        if correct {
            ok += 1;
            if let Some(l) = loc {
                locs.push(l);
                if r.location_determined() == Some(false) {
                    flagged += 1;
                } else {
                    unflagged_locs.push(l);
                }
                if l < 5.0 {
                    within5 += 1;
                }
            }
        } else {
            misses.push(format!(
                "{} → {} ({:.2} × floor, confidence {:.2})",
                f.file_name().and_then(|s| s.to_str()).unwrap_or("?"),
                r.recognized.as_deref().unwrap_or("unknown"),
                r.fit_ratio().unwrap_or(f64::NAN),
                r.confidence
            ));
        }
        if args.records.is_some() {
            let loc_truth = if args.leave_one_out { None } else { loc };
            let rec = crate::calibration::Record::of(
                &args.models.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" "),
                &truth.model,
                !args.leave_one_out,
                crate::touch::noise_sigma(&touch).map_or(f64::NAN, |s| s * 3f64.sqrt()),
                &r,
                loc_truth,
                false,
            );
            records += &serde_json::to_string(&rec)?;
            records.push('\n');
        }
        if args.verbose {
            // Search failure or a real confusion? The true pose, refined, on the true model.
            let truth_fit = db.iter().find(|m| m.name == truth.model).zip(r.estimates.first()).map(|(m, est)| {
                let mut sp = params.search.superposer(m, est);
                let pose = truth.model_from_data();
                let (_, e) = crate::recognition::search::refine_pose(&mut sp, pose, params.search.refine_iterations);
                e / r.model(&m.name).and_then(|x| x.floor_mm).unwrap_or(f64::NAN)
            });
            let cands: usize = r.models.iter().map(|m| m.candidates.len()).sum();
            eprintln!(
                "{:<28} truth {:<16} got {:<16} conf {:.3}  fit {:>6.2} × floor  truth model {:>6.2}, at the true pose {:>6.2}  loc {:>8} mm  {:.2} s  {} candidates{}",
                f.file_name().and_then(|s| s.to_str()).unwrap_or("?"),
                truth.model,
                r.recognized.as_deref().unwrap_or("unknown"),
                r.confidence,
                r.fit_ratio().unwrap_or(f64::NAN),
                r.model(&truth.model).and_then(|m| m.fit_ratio()).unwrap_or(f64::NAN),
                truth_fit.unwrap_or(f64::NAN),
                loc.map_or("-".into(), |l| format!("{l:.2}")),
                r.seconds,
                cands,
                if r.scanned {
                    "  (scanned)"
                } else if r.widened {
                    "  (widened)"
                } else {
                    ""
                }
            );
        }
    }
    logger.finish()?;
    if let Some(path) = &args.records {
        crate::io::write_atomic(path, records.as_bytes()).map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))?;
    }
    let total_secs = t_all.elapsed().as_secs_f64();
    let n = files.len();
    let (lo, hi) = wilson(ok, n);
    let (lm, lp) = median_p90(&locs).unwrap_or((f64::NAN, f64::NAN));
    let (sm, sp90) = median_p90(&secs).unwrap_or((f64::NAN, f64::NAN));
    // The right answers that say their location is determined: how far off they are, and how
    // many are farther than the rule allows (a confident wrong place).
    let (um, up) = median_p90(&unflagged_locs).unwrap_or((f64::NAN, f64::NAN));
    let determined_off = unflagged_locs.iter().filter(|&&l| l > crate::recognition::recognize::LOCATION_DETERMINED_MM).count();
    if args.json {
        let num = |x: f64| if x.is_finite() { serde_json::json!(x) } else { serde_json::Value::Null };
        let summary = serde_json::json!({
            "touches": n,
            "models": models.len(),
            "leave_one_out": args.leave_one_out,
            "right": ok,
            "top1": ok as f64 / n as f64,
            "top1_wilson95": [lo, hi],
            "unknown": unknown,
            "wrong": wrong,
            "wrong_naming_truth_among_ties": wrong_hedged,
            "confidently_wrong": wrong - wrong_hedged,
            "localization_median_mm": num(lm),
            "localization_p90_mm": num(lp),
            "right_location_not_determined": flagged,
            "right_location_determined_localization_median_mm": num(um),
            "right_location_determined_localization_p90_mm": num(up),
            "right_location_determined_but_off": determined_off,
            "seconds_per_touch_median": num(sm),
            "seconds_per_touch_p90": num(sp90),
            "wall_seconds": total_secs,
            "load_seconds": load_secs,
            "warm_seconds": warm_secs,
            "peak_resident_mb": peak_resident_mb(),
            "model_memory_mb": memory_mb(&models),
            "largest_result_mb": result_mb(&largest_result),
            "stages": stages,
            "machine": machine(),
            "per_touch": per_touch,
        });
        println!("{summary}");
        return Ok(());
    }
    println!(
        "| touches | top-1 (Wilson 95%) | localization median / p90, mm | right model and within 5 mm | s per touch, median | model load + tables, s |"
    );
    println!("|---|---|---|---|---|---|");
    println!(
        "| {n} | {ok}/{n} = {:.1}% ({:.1}–{:.1}) | {lm:.2} / {lp:.2} | {:.1}% | {sm:.3} | {load_secs:.1} |",
        100.0 * ok as f64 / n as f64,
        100.0 * lo,
        100.0 * hi,
        100.0 * within5 as f64 / n as f64
    );
    println!(
        "\nwall time over all touches (reading, recognition{}): {total_secs:.2} s",
        if args.rrd.is_some() { ", Rerun logging" } else { "" }
    );
    if let Some(w) = warm_secs {
        println!("warm-up before the first touch (--warm: the BVHs and local bounds built): {w:.2} s");
    }
    println!(
        "time by stage (thread-seconds summed over models): lookup {:.2} s, screening {:.2} s ({} distance queries), local searches {:.2} s ({} distance queries); peak resident memory {}",
        stages.lookup_s,
        stages.screening_s,
        stages.screening_queries,
        stages.search_s,
        stages.search_queries,
        peak_resident_mb().map_or("unknown".into(), |m| format!("{m:.0} MB"))
    );
    println!("memory of the models, by part (MB): {}", mb_parts_text(&memory_mb(&models)));
    println!("machine: {}", machine_text(&machine()));
    println!("largest recognition result of one touch, by part (MB): {}", mb_parts_text(&result_mb(&largest_result)));
    println!(
        "\nlocation flagged as not determined: {flagged}/{} right answers; the others: localization median / p90 {um:.2} / {up:.2} mm, {determined_off} of them more than {} mm off",
        locs.len(),
        crate::recognition::recognize::LOCATION_DETERMINED_MM
    );
    println!("tied within the noise: {tied}/{n} touches, {tied_wrong} of them wrong");
    println!(
        "\nanswers{}: {} named right, {unknown} unknown, {wrong} named wrong ({wrong_hedged} of them name the right model among their ties, {} confidently wrong)",
        if args.leave_one_out { " (each touch's model left out)" } else { "" },
        n - unknown - wrong,
        wrong - wrong_hedged
    );
    if !named_answers.is_empty() {
        println!(
            "\nreliability of the named answers (confidence = probability that the named model is right):\n\n{}",
            crate::calibration::Reliability::of(&named_answers).markdown()
        );
    }
    if !misses.is_empty() {
        println!("\nmisses: {}", misses.join(", "));
    }
    Ok(())
}

/// One variant of `tactus bench --ablate`: its name and what it switches off.
struct Variant {
    name: &'static str,
    params: RecognizeParams,
}

/// The rotation search's tolerance before issue 11's eleventh round, degrees: the ablation's
/// variant that measures the coarser default.
const FINE_THETA_TOL_DEG: f64 = 0.05;

/// `tactus bench --ablate`: every touch recognized under each variant in turn (the order
/// rotates from touch to touch, so that drift in the machine's speed spreads over all).
fn run_ablation(files: &[PathBuf], models: &[Model], base: &RecognizeParams, load_secs: f64, only: &[String]) -> anyhow::Result<()> {
    use crate::recognition::superposition::MeshDistance;
    let off = |f: &dyn Fn(&mut RecognizeParams)| {
        let mut p = *base;
        f(&mut p);
        p
    };
    let no_grid = |p: &mut RecognizeParams| {
        if p.search.mesh_distance == MeshDistance::Local {
            p.search.mesh_distance = MeshDistance::LocalKdTree;
        }
    };
    let unbounded = |p: &mut RecognizeParams| p.search.bounded_sums = false;
    let every_entry = |p: &mut RecognizeParams| p.lookup_every_entry = true;
    let pairwise = |p: &mut RecognizeParams| p.pairwise_thinning = true;
    let full_sort = |p: &mut RecognizeParams| p.full_sort_lookups = true;
    let per_model = |p: &mut RecognizeParams| p.lookup_per_model = true;
    let no_reuse = |p: &mut RecognizeParams| p.search.reuse_projections = false;
    let index_order = |p: &mut RecognizeParams| p.search.far_first = false;
    let uncapped = |p: &mut RecognizeParams| p.search.capped_queries = false;
    let unfloored = |p: &mut RecognizeParams| p.search.local_floors = false;
    let unshared = |p: &mut RecognizeParams| p.unshared_scan_bound = true;
    let models_only = |p: &mut RecognizeParams| p.models_in_parallel_only = true;
    let from_scratch = |p: &mut RecognizeParams| p.lift_from_scratch = true;
    let iterative = |p: &mut RecognizeParams| p.iterative_rotations = true;
    let far_per_candidate = |p: &mut RecognizeParams| p.far_order_per_candidate = true;
    let all_off = |p: &mut RecognizeParams| {
        for f in [
            &no_grid as &dyn Fn(&mut RecognizeParams),
            &unbounded,
            &every_entry,
            &pairwise,
            &full_sort,
            &per_model,
            &no_reuse,
            &index_order,
            &uncapped,
            &unfloored,
            &unshared,
            &models_only,
            &from_scratch,
            &iterative,
            &far_per_candidate,
        ] {
            f(p);
        }
    };
    let unbudgeted = |p: &mut RecognizeParams| p.screen.budget = 0;
    let scan_all = |p: &mut RecognizeParams| p.widen.scan_within = 0.0;
    let fine_theta = |p: &mut RecognizeParams| p.search.theta_tol_deg = FINE_THETA_TOL_DEG;
    let from_sites = |p: &mut RecognizeParams| p.screen.contention = 0.0;
    let mut variants = vec![
        Variant { name: "all on", params: *base },
        Variant { name: "without the nearest-vertex grid", params: off(&no_grid) },
        Variant { name: "without the bounded sums", params: off(&unbounded) },
        Variant { name: "without the k1-ordered lookup", params: off(&every_entry) },
        Variant { name: "without the grid thinning of the lookup", params: off(&pairwise) },
        Variant { name: "every hit of a lookup sorted, not the prefixes it reads", params: off(&full_sort) },
        Variant { name: "the budgeted lookups per model, not nearest first across the models", params: off(&per_model) },
        Variant { name: "without the refinement's reused projections", params: off(&no_reuse) },
        Variant { name: "bounded sums in index order, not farthest point first", params: off(&index_order) },
        Variant { name: "far queries not capped by what is left of their sum", params: off(&uncapped) },
        Variant { name: "the screening's sums without their nearest-vertex lower bounds first", params: off(&unfloored) },
        Variant { name: "without the scan's shared bound", params: off(&unshared) },
        Variant { name: "models in parallel, not their candidates", params: off(&models_only) },
        Variant { name: "a lifted budget's pass from scratch, not from the budgeted one", params: off(&from_scratch) },
        Variant { name: "a screened placement's rotation by nalgebra's iterative extraction, not in closed form", params: off(&iterative) },
        Variant {
            name: "the far-first order sorted again for every screened candidate, not once per side",
            params: off(&far_per_candidate),
        },
        Variant { name: "all off", params: off(&all_off) },
    ];
    // The two that change what is computed, when they are on: each against all on, with
    // how many answers stay the same.
    if base.screen.budget > 0 {
        variants.push(Variant { name: "without the screening budget (changes answers)", params: off(&unbudgeted) });
    }
    if base.widen.scan_within > 0.0 {
        variants.push(Variant { name: "the scan over every model (changes answers)", params: off(&scan_all) });
    }
    if base.search.theta_tol_deg > FINE_THETA_TOL_DEG {
        variants
            .push(Variant { name: "the rotation search to 0.05°, not its default tolerance (changes answers)", params: off(&fine_theta) });
    }
    if base.screen.contention > 0.0 && !base.screen.start_from_screened {
        variants.push(Variant {
            name: "every full search from its candidate's site, not by contention (changes answers)",
            params: off(&from_sites),
        });
    }
    if !only.is_empty() {
        variants.retain(|v| v.name == "all on" || only.iter().any(|o| v.name.contains(o.as_str())));
        anyhow::ensure!(variants.len() > 1, "--only {only:?}: no variant's name contains it");
    }
    let k = variants.len();
    let mut secs = vec![Vec::new(); k];
    let mut ratios = vec![Vec::new(); k];
    let mut queries = vec![0u64; k];
    let mut same = vec![0usize; k];
    for (t, f) in files.iter().enumerate() {
        let touch = Touch::read(f)?;
        let mut results: Vec<Option<crate::recognition::Recognition>> = (0..k).map(|_| None).collect();
        for j in 0..k {
            let v = (j + t) % k;
            let r = recognize_with(models, &touch, &variants[v].params, &Progress::default()).with_context(|| f.display().to_string())?;
            results[v] = Some(r);
        }
        let results: Vec<crate::recognition::Recognition> = results.into_iter().flatten().collect();
        let answer = |r: &crate::recognition::Recognition| (r.recognized.clone(), r.best().map(|b| b.error));
        for (v, r) in results.iter().enumerate() {
            secs[v].push(r.seconds);
            ratios[v].push(r.seconds / results[0].seconds.max(1e-9));
            queries[v] += r.models.iter().map(|m| m.evaluations()).sum::<u64>();
            // The same answer: the same model named, with errors equal to 1e-9 mm (or neither
            // with a registration).
            let (a, b) = (answer(r), answer(&results[0]));
            let same_error = match (a.1, b.1) {
                (Some(x), Some(y)) => (x - y).abs() <= 1e-9,
                (None, None) => true,
                _ => false,
            };
            same[v] += usize::from(a.0 == b.0 && same_error);
        }
        eprintln!(
            "{}: {}",
            f.file_name().and_then(|s| s.to_str()).unwrap_or("?"),
            results.iter().map(|r| format!("{:.3} s", r.seconds)).collect::<Vec<_>>().join(", ")
        );
    }
    let n = files.len();
    println!("{n} touches, {} models (loaded in {load_secs:.1} s), each variant in one run:\n", models.len());
    println!(
        "| variant | s per touch, median | distance queries per touch | time against all on, median of the per-touch ratios | same answer as all on |"
    );
    println!("|---|---:|---:|---:|---:|");
    for (v, var) in variants.iter().enumerate() {
        let (m, _) = median_p90(&secs[v]).unwrap_or((f64::NAN, f64::NAN));
        let (r, _) = median_p90(&ratios[v]).unwrap_or((f64::NAN, f64::NAN));
        println!("| {} | {m:.3} | {:.0} | {r:.2} | {}/{n} |", var.name, queries[v] as f64 / n as f64, same[v]);
    }
    if let Some(mb) = peak_resident_mb() {
        println!("\nPeak resident memory: {mb:.0} MB.");
    }
    println!("Machine: {}.", machine_text(&machine()));
    Ok(())
}

/// The database's memory by part ([`Model::memory`], summed over the models), MB, with the
/// total and the mean per model.
fn memory_mb(models: &[Model]) -> serde_json::Value {
    let mut sum = crate::recognition::model::ModelMemory::default();
    for m in models {
        sum += m.memory();
    }
    let mb = |b: usize| b as f64 / (1024.0 * 1024.0);
    let m = &sum.mesh;
    serde_json::json!({
        "geometry": mb(m.geometry),
        "adjacency": mb(m.adjacency),
        "kd_tree": mb(m.kd_tree),
        "bvh": mb(m.bvh),
        "near_grid": mb(m.near_grid),
        "local_bounds": mb(m.local_bounds),
        "table": mb(sum.table),
        "rings": mb(sum.rings),
        "total": mb(sum.total()),
        "per_model": mb(sum.total()) / models.len().max(1) as f64,
    })
}

/// Parts in MB, `{"part": MB, …}`, as one line: `part 1.2, other 3.4`.
fn mb_parts_text(parts: &serde_json::Value) -> String {
    parts
        .as_object()
        .map_or(String::new(), |o| o.iter().map(|(k, v)| format!("{k} {:.1}", v.as_f64().unwrap_or(0.0))).collect::<Vec<_>>().join(", "))
}

/// The distance queries of a recognition's kept local searches by where they started: from
/// their candidates' screened poses (the rigid refinement alone), from the site for a model
/// in contention, and from the site otherwise (the winner's alternative searches, a closed
/// form's searches, a candidate with no screened pose, or every search with `--contention 0`).
fn search_queries_by_start(r: &crate::recognition::Recognition) -> serde_json::Value {
    let (mut screened, mut contended, mut other) = (0u64, 0u64, 0u64);
    for s in r.models.iter().flat_map(|m| &m.searches) {
        match (s.from_screened, s.contended) {
            (true, _) => screened += s.evaluations(),
            (false, true) => contended += s.evaluations(),
            (false, false) => other += s.evaluations(),
        }
    }
    serde_json::json!({ "screened_pose": screened, "site_in_contention": contended, "site_other": other })
}

/// A recognition's [`ResultMemory`] in MB, by part.
fn result_mb(m: &ResultMemory) -> serde_json::Value {
    let mb = |b: usize| b as f64 / (1024.0 * 1024.0);
    serde_json::json!({
        "candidates": mb(m.candidates),
        "screening": mb(m.screening),
        "searches": mb(m.searches),
        "total": mb(m.total()),
    })
}

/// `tactus bench --sets`: every set recognized jointly after each of its touches.
fn run_sets(args: &BenchArgs, dir: &std::path::Path, models: &[Model], params: &RecognizeParams) -> anyhow::Result<()> {
    use crate::experiment::multitouch::{read_set, run_sequence, sequences_markdown};
    let rd = std::fs::read_dir(dir).with_context(|| format!("{}: cannot list the folder", dir.display()))?;
    let mut sets: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.join("truth.json").exists()).collect();
    sets.sort();
    if args.limit > 0 {
        sets.truncate(args.limit);
    }
    anyhow::ensure!(!sets.is_empty(), "{}: no set folders (each with t0.json, … and truth.json)", dir.display());
    let joint = crate::recognition::JointParams::default();
    let mut outcomes = Vec::new();
    let mut proposed = Vec::new();
    // Every set read and its truth checked against the database before the first recognition.
    for s in &sets {
        refuse_absent_model(&s.join("truth.json"), &read_set(s)?.1.model, models, args.leave_one_out)?;
    }
    for s in &sets {
        let (touches, truth) = read_set(s)?;
        let db: Vec<&Model> = models.iter().filter(|m| !(args.leave_one_out && m.name == truth.model)).collect();
        anyhow::ensure!(!db.is_empty(), "{}: leaving {} out leaves no model", s.display(), truth.model);
        let contacts: Vec<nalgebra::Point3<f64>> = truth.contacts_model.iter().map(|c| nalgebra::Point3::from(*c)).collect();
        let name = s.file_name().and_then(|n| n.to_str()).unwrap_or("set").to_string();
        let o = run_sequence(&name, &db, &touches, &truth.model, &contacts, params, &joint)?;
        if args.verbose {
            let line: Vec<String> = o
                .prefixes
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    format!(
                        "{}: {} {:.3}{}{} {}",
                        k + 1,
                        p.recognized.as_deref().unwrap_or("unknown"),
                        p.confidence,
                        if p.right { "" } else { " WRONG" },
                        if p.decided { " decided" } else { "" },
                        p.contact_error_mm.map_or("-".to_string(), |e| format!("{e:.2} mm"))
                    )
                })
                .collect();
            eprintln!("{name} ({}): {}", truth.model, line.join(" | "));
        }
        outcomes.push(o);
        if let Some(noise) = args.proposed_noise {
            anyhow::ensure!(noise.is_finite() && (0.0..=5.0).contains(&noise), "--proposed-noise must be in [0, 5] mm, got {noise}");
            let model = models
                .iter()
                .find(|m| m.name == truth.model)
                .with_context(|| format!("{}: model {} is not in the database", s.display(), truth.model))?;
            let r = &truth.rotation;
            let pose = crate::experiment::multitouch::Pose {
                rotation: nalgebra::Matrix3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2]),
                translation: nalgebra::Vector3::from(truth.translation),
            };
            let sim = crate::touch::simulate::SimulateParams { noise_mm: noise, ..crate::touch::simulate::SimulateParams::default() };
            let seed = proposed.len() as u64 + 1;
            let p = crate::experiment::multitouch::proposed_from(
                &name,
                model,
                &db,
                &touches[0],
                contacts[0],
                &pose,
                touches.len(),
                &sim,
                params,
                &joint,
                seed,
            )?;
            if args.verbose {
                let line: Vec<String> = p
                    .prefixes
                    .iter()
                    .enumerate()
                    .map(|(k, q)| {
                        format!(
                            "{}: {} {:.3}{} {}",
                            k + 1,
                            q.recognized.as_deref().unwrap_or("unknown"),
                            q.confidence,
                            if q.decided { " decided" } else { "" },
                            q.contact_error_mm.map_or("-".to_string(), |e| format!("{e:.2} mm"))
                        )
                    })
                    .collect();
                eprintln!("{name} proposed: {}", line.join(" | "));
            }
            proposed.push(p);
        }
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "sets": outcomes, "proposed": proposed, "peak_resident_mb": peak_resident_mb(), "machine": machine() })
        );
    } else {
        println!(
            "{} sets of {}{}\n",
            outcomes.len(),
            dir.display(),
            if args.leave_one_out { ", each against the database without its model" } else { "" }
        );
        print!("{}", sequences_markdown(&outcomes));
        if !proposed.is_empty() {
            println!(
                "\nThe same sets from their first touch on, each next touch where `tactus propose` says (simulated on the truth's object and pose, ±{} mm):\n",
                args.proposed_noise.unwrap_or(0.0)
            );
            print!("{}", sequences_markdown(&proposed));
        }
        if let Some(mb) = peak_resident_mb() {
            println!("Peak resident memory: {mb:.0} MB.");
        }
        println!("Machine: {}.", machine_text(&machine()));
    }
    Ok(())
}

/// Refuses a truth whose model the database does not hold (a misspelt name, a model file left
/// out), unless the run leaves each touch's model out anyway: its every answer would be counted
/// wrong, and said nowhere.
/// The touch files of a folder (`*.json` but not `*.truth.json`), sorted by name; an error
/// naming the folder when it cannot be listed or holds none.
pub fn touch_files(dir: &std::path::Path) -> anyhow::Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).with_context(|| format!("{}: cannot list the folder", dir.display()))?;
    let mut files: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json") && !p.to_string_lossy().ends_with(".truth.json"))
        .collect();
    files.sort();
    anyhow::ensure!(!files.is_empty(), "{}: no touch files", dir.display());
    Ok(files)
}

/// The truth file of a touch file (`NAME.truth.json` beside it or in `../truth/`) and its
/// truth; an error naming the touch when there is none.
pub fn truth_of(touch: &std::path::Path) -> anyhow::Result<(PathBuf, Truth)> {
    let path = Truth::path_for(touch)
        .into_iter()
        .find(|p| p.exists())
        .with_context(|| format!("{}: no truth file beside it or in ../truth/", touch.display()))?;
    let truth = Truth::read(&path)?;
    Ok((path, truth))
}

/// Refuses a truth naming a model the database lacks (unless each touch leaves its model out).
pub fn refuse_absent_model(truth: &std::path::Path, model: &str, models: &[Model], leave_one_out: bool) -> anyhow::Result<()> {
    if leave_one_out || models.iter().any(|m| m.name == model) {
        return Ok(());
    }
    anyhow::bail!(
        "{}: the truth names model `{model}`, which the database does not hold; add its file, or measure unknown answers with --leave-one-out",
        truth.display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_machine_line_names_what_it_knows_and_says_what_it_does_not() {
        let known = serde_json::json!({
            "cpu": "AMD EPYC", "cores": 2, "threads": 2, "memory_mb": 24105.0,
            "build": { "version": "0.1.0", "debug_assertions": true, "gui": true, "rerun": false },
        });
        assert_eq!(
            machine_text(&known),
            "AMD EPYC, 2 cores (2 threads), 24105 MB; tactus 0.1.0 with debug assertions (the dev or test profile), features: gui"
        );
        let unknown = serde_json::json!({
            "cpu": null, "cores": 1, "threads": 1, "memory_mb": null,
            "build": { "version": "0.1.0", "debug_assertions": false, "gui": false, "rerun": false },
        });
        assert_eq!(
            machine_text(&unknown),
            "processor unknown, 1 core (1 thread), memory unknown; tactus 0.1.0 without debug assertions, features: none"
        );
        // This process's own: its cores and the build it is.
        let m = machine();
        assert_eq!(m["cores"].as_u64(), Some(std::thread::available_parallelism().map_or(1, |n| n.get()) as u64));
        assert_eq!(m["build"]["debug_assertions"], cfg!(debug_assertions));
    }
}
