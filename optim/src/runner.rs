//! The executor that runs an ask/tell optimiser on a parallel evaluator, with observers and
//! atomic checkpoints. It is separate from the algorithms (as in argmin): an optimiser is a state
//! machine; the runner drives it; observers (progress, CSV log) only watch.

use crate::cmaes::CmaEs;
use crate::error::{OptimError, Result};
use crate::eval::Evaluator;
use crate::io::write_atomic;
use crate::pibb::Pibb;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The interface the runner needs; CMA-ES and PI^BB implement it.
pub trait AskTell: Serialize + DeserializeOwned + Send {
    /// Short name (`cmaes`, `pibb`).
    fn name(&self) -> &'static str;
    /// Candidates of the next generation.
    fn ask(&mut self) -> Vec<Vec<f64>>;
    /// Their values, in the same order.
    fn tell(&mut self, values: &[f64]) -> Result<()>;
    /// Best solution seen and its value.
    fn best(&self) -> (Vec<f64>, f64);
    /// Current mean.
    fn mean(&self) -> Vec<f64>;
    /// Current step size / exploration.
    fn sigma(&self) -> f64;
    /// Completed generations.
    fn generation(&self) -> usize;
    /// Evaluations told.
    fn evaluations(&self) -> usize;
    /// The optimiser's own stop reason, if any.
    fn stop_reason(&self) -> Option<String>;
}

/// `AskTell` for an optimiser whose inherent methods already have the trait's names.
macro_rules! ask_tell_by_inherent_methods {
    ($t:ty, $name:literal, $stop:expr) => {
        impl AskTell for $t {
            fn name(&self) -> &'static str {
                $name
            }
            fn ask(&mut self) -> Vec<Vec<f64>> {
                <$t>::ask(self)
            }
            fn tell(&mut self, values: &[f64]) -> Result<()> {
                <$t>::tell(self, values)
            }
            fn best(&self) -> (Vec<f64>, f64) {
                let (x, f) = <$t>::best(self);
                (x.to_vec(), f)
            }
            fn mean(&self) -> Vec<f64> {
                <$t>::mean(self)
            }
            fn sigma(&self) -> f64 {
                <$t>::sigma(self)
            }
            fn generation(&self) -> usize {
                <$t>::generation(self)
            }
            fn evaluations(&self) -> usize {
                <$t>::evaluations(self)
            }
            fn stop_reason(&self) -> Option<String> {
                let stop: fn(&$t) -> Option<String> = $stop;
                stop(self)
            }
        }
    };
}

ask_tell_by_inherent_methods!(CmaEs, "cmaes", |es| es.stop().map(|s| s.to_string()));
// PI^BB has no stopping rule of its own: the runner's limits end it
ask_tell_by_inherent_methods!(Pibb, "pibb", |_| None);

/// One line of the run log.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerationRecord {
    /// Generation just completed (1-based).
    pub generation: usize,
    /// Evaluations so far.
    pub evaluations: usize,
    /// Best value of this generation.
    pub best: f64,
    /// Mean value of this generation.
    pub mean: f64,
    /// Best value so far.
    #[serde(with = "crate::serde_f64")]
    pub best_so_far: f64,
    /// Step size after the update.
    pub sigma: f64,
}

/// Watches a run; every method has a default that does nothing.
pub trait Observer {
    /// After each generation, with the generation's values.
    fn on_generation(&mut self, _record: &GenerationRecord, _values: &[f64]) {}
}

/// Writes `generation,evaluations,best,mean,best_so_far,sigma` to a CSV file after every
/// generation (the whole file, atomically).
pub struct CsvLog {
    path: std::path::PathBuf,
    text: String,
}

impl CsvLog {
    /// A log at `path`, continuing `history` (empty for a fresh run).
    pub fn new(path: &Path, history: &[GenerationRecord]) -> Self {
        let mut log = CsvLog {
            path: path.to_path_buf(),
            text: "generation,evaluations,best,mean,best_so_far,sigma\n".into(),
        };
        for r in history {
            log.push(r);
        }
        log
    }

    fn push(&mut self, r: &GenerationRecord) {
        use std::fmt::Write;
        let _ = writeln!(
            self.text,
            "{},{},{},{},{},{}",
            r.generation, r.evaluations, r.best, r.mean, r.best_so_far, r.sigma
        );
    }
}

impl Observer for CsvLog {
    fn on_generation(&mut self, record: &GenerationRecord, _values: &[f64]) {
        self.push(record);
        // a failed log write must not stop the optimisation; the checkpoint is what matters
        let _ = write_atomic(&self.path, self.text.as_bytes());
    }
}

/// Everything a stopped run needs to go on exactly as it would have.
#[derive(Serialize, Deserialize)]
#[serde(bound = "")]
pub struct Checkpoint<O: AskTell> {
    /// Optimiser state (including its RNG).
    pub optimizer: O,
    /// Log so far.
    pub history: Vec<GenerationRecord>,
    /// Seed of the evaluations.
    pub run_seed: u64,
}

impl<O: AskTell> Checkpoint<O> {
    /// Writes the checkpoint atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string(self).map_err(|e| OptimError::Checkpoint {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        write_atomic(path, text.as_bytes()).map_err(|e| OptimError::Checkpoint {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    }

    /// Reads a checkpoint.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| OptimError::Checkpoint {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        serde_json::from_str(&text).map_err(|e| OptimError::Checkpoint {
            path: path.display().to_string(),
            message: format!("not a valid checkpoint: {e}"),
        })
    }
}

/// Limits of a run.
#[derive(Clone, Copy, Debug)]
pub struct RunLimits {
    /// Stop after this many generations in total.
    pub max_generations: usize,
    /// Stop after this many evaluations in total.
    pub max_evaluations: usize,
    /// Stop when the best value is ≤ this.
    pub target: Option<f64>,
}

/// How a run ended.
#[derive(Clone, Debug, Serialize)]
pub struct RunOutcome {
    /// Best solution.
    pub best_x: Vec<f64>,
    /// Its value.
    pub best_f: f64,
    /// Evaluations.
    pub evaluations: usize,
    /// Generations.
    pub generations: usize,
    /// Why it stopped.
    pub stop: String,
}

/// Runs `opt` until a limit or its own stop criterion, evaluating `f(x, seed)` on `eval`, telling
/// `observers`, and checkpointing after every generation when `checkpoint` is given.
pub fn run<O: AskTell>(
    opt: &mut O,
    history: &mut Vec<GenerationRecord>,
    eval: &Evaluator,
    f: &(dyn Fn(&[f64], u64) -> f64 + Sync),
    limits: RunLimits,
    observers: &mut [&mut dyn Observer],
    checkpoint: Option<&Path>,
) -> Result<RunOutcome> {
    let stop = loop {
        if let Some(r) = opt.stop_reason() {
            break r;
        }
        if opt.generation() >= limits.max_generations {
            break "max generations".to_string();
        }
        if opt.evaluations() >= limits.max_evaluations {
            break "max evaluations".to_string();
        }
        if let Some(t) = limits.target {
            if opt.best().1 <= t {
                break "target reached".to_string();
            }
        }
        let xs = opt.ask();
        let values = eval.evaluate(opt.generation() as u64, &xs, f);
        opt.tell(&values)?;
        let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        let record = GenerationRecord {
            generation: opt.generation(),
            evaluations: opt.evaluations(),
            best: finite.iter().copied().fold(f64::INFINITY, f64::min),
            mean: finite.iter().sum::<f64>() / finite.len().max(1) as f64,
            best_so_far: opt.best().1,
            sigma: opt.sigma(),
        };
        history.push(record.clone());
        for o in observers.iter_mut() {
            o.on_generation(&record, &values);
        }
        if let Some(path) = checkpoint {
            // the state is cloned through serde so that the checkpoint holds exactly what resumes
            let ck = CheckpointRef {
                optimizer: &*opt,
                history,
                run_seed: eval.run_seed(),
            };
            let text = serde_json::to_string(&ck).map_err(|e| OptimError::Checkpoint {
                path: path.display().to_string(),
                message: e.to_string(),
            })?;
            write_atomic(path, text.as_bytes()).map_err(|e| OptimError::Checkpoint {
                path: path.display().to_string(),
                message: e.to_string(),
            })?;
        }
    };
    let (best_x, best_f) = opt.best();
    Ok(RunOutcome {
        best_x,
        best_f,
        evaluations: opt.evaluations(),
        generations: opt.generation(),
        stop,
    })
}

#[derive(Serialize)]
#[serde(bound = "")]
struct CheckpointRef<'a, O: AskTell> {
    optimizer: &'a O,
    history: &'a [GenerationRecord],
    run_seed: u64,
}
