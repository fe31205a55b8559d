//! The Python extension module `nao_kick._core` (built by maturin with the `python` feature).
//!
//! It exposes the Rust kick environment, the batch evaluator and the optimisers; the Gymnasium
//! classes live in the pure-Python layer (`env/python/nao_kick/`). Long work runs with the GIL
//! released (`py.detach`). Errors: a bad action or option is a `ValueError` naming what is wrong;
//! anything else from the simulator is a `RuntimeError`.

use crate::{
    ActionMode, BatchEvaluator, EnvError, KickContext, KickEnv, KickEnvConfig, StepResult,
};
use nao_kick_optim::cmaes::{CmaEs, CmaOptions};
use nao_kick_optim::pibb::{CovarianceUpdate, Pibb, PibbOptions};
use nao_kick_sim::kinematics::Side;
use nao_kick_sim::motion::bezier::BezierKick;
use nao_kick_sim::motion::dmp_kick::DmpKick;
use nao_kick_sim::WorldConfig;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::Mutex;

fn to_py(e: EnvError) -> PyErr {
    match e {
        EnvError::BadAction(m) => PyValueError::new_err(m),
        EnvError::Sim(nao_kick_sim::SimError::InvalidInput(m)) => PyValueError::new_err(m),
        other => PyRuntimeError::new_err(other.to_string()),
    }
}

/// Options accepted from Python (keyword arguments of the env, the evaluator and
/// `evaluate_batch`), kept as given so that an env pickles by its options.
#[derive(Clone, Debug, Default)]
struct Options {
    pairs: Vec<(String, OptionValue)>,
}

#[derive(Clone, Debug)]
enum OptionValue {
    Float(f64),
    Text(String),
    Pair([f64; 2]),
}

const KNOWN: &[&str] = &[
    "leg",
    "ball_noise_m",
    "motor_spread",
    "turf_spread",
    "ball_offset_m",
    "speed",
    "action",
    "action_scale",
    "world",
    "kick",
    "max_roll_s",
    "n_weights",
];

impl Options {
    fn from_dict(d: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut pairs = Vec::new();
        let Some(d) = d else {
            return Ok(Options::default());
        };
        for (k, v) in d.iter() {
            let key: String = k.extract()?;
            if !KNOWN.contains(&key.as_str()) {
                return Err(PyValueError::new_err(format!(
                    "unknown option `{key}`; known: {}",
                    KNOWN.join(", ")
                )));
            }
            let val = match key.as_str() {
                "leg" | "action" | "world" | "kick" => OptionValue::Text(
                    v.extract::<String>()
                        .or_else(|_| v.str().map(|s| s.to_string()))
                        .map_err(|_| {
                            PyValueError::new_err(format!("option `{key}` must be a string"))
                        })?,
                ),
                "ball_offset_m" => {
                    let xy: Vec<f64> = v.extract().map_err(|_| {
                        PyValueError::new_err(
                            "option `ball_offset_m` must be two floats (x, y) in m",
                        )
                    })?;
                    if xy.len() != 2 {
                        return Err(PyValueError::new_err(format!(
                            "option `ball_offset_m` takes (x, y), got {} values",
                            xy.len()
                        )));
                    }
                    OptionValue::Pair([xy[0], xy[1]])
                }
                _ => OptionValue::Float(v.extract::<f64>().map_err(|_| {
                    PyValueError::new_err(format!("option `{key}` must be a number"))
                })?),
            };
            pairs.push((key, val));
        }
        Ok(Options { pairs })
    }

    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in &self.pairs {
            match v {
                OptionValue::Float(x) => d.set_item(k, x)?,
                OptionValue::Text(s) => d.set_item(k, s)?,
                OptionValue::Pair(p) => d.set_item(k, (p[0], p[1]))?,
            }
        }
        Ok(d)
    }

    fn config(&self) -> PyResult<KickEnvConfig> {
        let mut cfg = KickEnvConfig::default();
        let mut scale = 0.5;
        let mut raw = false;
        for (k, v) in &self.pairs {
            let bad = |why: String| PyValueError::new_err(format!("option `{k}`: {why}"));
            match (k.as_str(), v) {
                ("leg", OptionValue::Text(s)) => {
                    cfg.leg = match s.as_str() {
                        "left" => Side::Left,
                        "right" => Side::Right,
                        _ => {
                            return Err(bad(format!("must be \"left\" or \"right\", got \"{s}\"")))
                        }
                    }
                }
                ("ball_noise_m", OptionValue::Float(x)) => cfg.ball_noise_m = *x,
                ("motor_spread", OptionValue::Float(x)) => cfg.motor_spread = *x,
                ("turf_spread", OptionValue::Float(x)) => cfg.turf_spread = *x,
                ("ball_offset_m", OptionValue::Pair(p)) => cfg.context.ball_offset_m = *p,
                ("speed", OptionValue::Float(x)) => cfg.context.speed = *x,
                ("action", OptionValue::Text(s)) => match s.as_str() {
                    "offset" => raw = false,
                    "raw" => raw = true,
                    _ => return Err(bad(format!("must be \"offset\" or \"raw\", got \"{s}\""))),
                },
                ("action_scale", OptionValue::Float(x)) => {
                    if !(x.is_finite() && *x > 0.0) {
                        return Err(bad(format!("must be positive, got {x}")));
                    }
                    scale = *x
                }
                ("max_roll_s", OptionValue::Float(x)) => {
                    if !(x.is_finite() && *x >= 0.0) {
                        return Err(bad(format!("must be ≥ 0, got {x}")));
                    }
                    cfg.max_roll_s = *x
                }
                ("n_weights", OptionValue::Float(x)) => {
                    if !(x.fract() == 0.0 && *x >= 2.0 && *x <= 500.0) {
                        return Err(bad(format!("must be a whole number in 2..=500, got {x}")));
                    }
                    cfg.dmp.n_weights = *x as usize
                }
                ("world", OptionValue::Text(p)) => {
                    cfg.world = WorldConfig::from_file(std::path::Path::new(p))
                        .map_err(|e| bad(e.to_string()))?;
                }
                ("kick", OptionValue::Text(p)) => {
                    // a Bézier kick (imitated) or a DMP kick file (e.g. a run folder's best_kick.toml)
                    let path = std::path::Path::new(p);
                    let text =
                        std::fs::read_to_string(path).map_err(|e| bad(format!("{p}: {e}")))?;
                    if text.contains("[dmp") {
                        cfg.base_dmp = Some(
                            DmpKick::from_file(path)
                                .map_err(|e| bad(e.to_string()))?
                                .file,
                        );
                    } else {
                        cfg.base_kick =
                            BezierKick::from_file(path).map_err(|e| bad(e.to_string()))?;
                    }
                }
                _ => return Err(bad("has the wrong type".into())),
            }
        }
        cfg.action = if raw {
            ActionMode::Raw
        } else {
            ActionMode::Offset { scale }
        };
        Ok(cfg)
    }
}

fn info_dict<'py>(py: Python<'py>, r: &StepResult) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let i = &r.info;
    d.set_item("distance_term", i.distance_term)?;
    d.set_item("fall_term", i.fall_term)?;
    d.set_item("zmp_term", i.zmp_term)?;
    d.set_item("physics_steps", i.physics_steps)?;
    d.set_item("seed", i.seed)?;
    d.set_item(
        "ball_offset_m",
        (i.context.ball_offset_m[0], i.context.ball_offset_m[1]),
    )?;
    d.set_item("speed", i.context.speed)?;
    d.set_item("blow_up", i.blow_up.clone())?;
    match &i.outcome {
        Some(o) => {
            d.set_item("fell", o.fell.is_some())?;
            d.set_item("fall_reason", o.fell.clone())?;
            d.set_item("hit", o.hit)?;
            d.set_item("ball_start", o.ball_start.to_vec().into_pyarray(py))?;
            d.set_item("ball_rest", o.ball_rest.to_vec().into_pyarray(py))?;
            d.set_item("distance_m", o.distance_m)?;
            d.set_item("direction_deg", o.direction_deg)?;
            d.set_item("max_zmp_outside_m", o.max_zmp_outside_m)?;
            d.set_item("min_zmp_margin_m", o.min_zmp_margin_m)?;
            d.set_item("max_torso_tilt_deg", o.max_torso_tilt_deg)?;
            d.set_item("ball_speed_m_s", o.ball_speed_m_s)?;
            d.set_item("foot_contact_speed_m_s", o.foot_contact_speed_m_s)?;
        }
        None => {
            d.set_item("fell", true)?;
            d.set_item("hit", false)?;
            d.set_item("distance_m", 0.0)?;
        }
    }
    // per-cycle costs for PI²: arrays over the 10 ms cycles
    let c = &i.step_costs;
    d.set_item(
        "step_zmp_outside_m",
        c.iter()
            .map(|s| s.zmp_outside_m)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    d.set_item(
        "step_effort",
        c.iter()
            .map(|s| s.effort)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    let acts: Vec<Vec<f64>> = c.iter().map(|s| s.activations.clone()).collect();
    let a = if acts.is_empty() {
        PyArray2::zeros(py, [0, 0], false)
    } else {
        PyArray2::from_vec2(py, &acts).map_err(|e| PyRuntimeError::new_err(e.to_string()))?
    };
    d.set_item("step_activations", a)?;
    Ok(d)
}

trait Override {
    fn overridden(&self, ball_offset_m: Option<(f64, f64)>, speed: Option<f64>) -> KickContext;
}

impl Override for KickContext {
    /// This context with the given parts replaced.
    fn overridden(&self, ball_offset_m: Option<(f64, f64)>, speed: Option<f64>) -> KickContext {
        KickContext {
            ball_offset_m: ball_offset_m.map_or(self.ball_offset_m, |(x, y)| [x, y]),
            speed: speed.unwrap_or(self.speed),
        }
    }
}

fn rows(actions: &PyReadonlyArray2<'_, f64>) -> Vec<Vec<f64>> {
    let a = actions.as_array();
    a.rows().into_iter().map(|r| r.to_vec()).collect()
}

/// The Rust kick environment: one episode is one kick.
#[pyclass(module = "nao_kick._core")]
pub struct RustKickEnv {
    env: Mutex<KickEnv>,
    options: Options,
    /// The options' context (resolved once: `config()` reads the files the options name).
    context: KickContext,
    last_wall: Mutex<f64>,
}

#[pymethods]
impl RustKickEnv {
    /// Builds the env from keyword options (see the package docs).
    #[new]
    #[pyo3(signature = (**options))]
    fn new(options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let options = Options::from_dict(options)?;
        let cfg = options.config()?;
        let context = cfg.context;
        let env = KickEnv::new(cfg).map_err(to_py)?;
        Ok(RustKickEnv {
            env: Mutex::new(env),
            options,
            context,
            last_wall: Mutex::new(f64::NAN),
        })
    }

    /// The options the env was built from (a fresh dict).
    fn options<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.options.to_dict(py)
    }

    /// Length of the action vector.
    #[getter]
    fn action_dim(&self) -> usize {
        self.env.lock().expect("env lock").action_dim()
    }

    /// Length of the observation vector.
    #[getter]
    fn observation_dim(&self) -> usize {
        self.env.lock().expect("env lock").observation_dim()
    }

    /// Starts an episode; `ball_offset_m` / `speed` override the env's context for it.
    #[pyo3(signature = (seed, ball_offset_m=None, speed=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: u64,
        ball_offset_m: Option<(f64, f64)>,
        speed: Option<f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let c = self.context.overridden(ball_offset_m, speed);
        let obs = self
            .env
            .lock()
            .expect("env lock")
            .reset_with(seed, c)
            .map_err(to_py)?;
        Ok(obs.into_pyarray(py))
    }

    /// Runs the kick; returns (reward, info). The GIL is released while it runs.
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(f64, Bound<'py, PyDict>)> {
        let a: Vec<f64> = action.as_array().to_vec();
        let env = &self.env;
        let r = py
            .detach(move || env.lock().expect("env lock").step(&a))
            .map_err(to_py)?;
        *self.last_wall.lock().expect("lock") = r.info.wall_seconds;
        Ok((r.reward, info_dict(py, &r)?))
    }

    /// Wall time of the last step, s (kept out of `info`, which must be deterministic).
    #[getter]
    fn last_wall_seconds(&self) -> f64 {
        *self.last_wall.lock().expect("lock")
    }

    /// The imitated kick's DMP weights.
    fn base_weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.env
            .lock()
            .expect("env lock")
            .base_weights()
            .into_pyarray(py)
    }

    /// The DMP weights an action stands for.
    fn weights_for<'py>(
        &self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let w = self
            .env
            .lock()
            .expect("env lock")
            .weights_for(&action.as_array().to_vec())
            .map_err(to_py)?;
        Ok(w.into_pyarray(py))
    }

    /// The kick file (TOML text, the format `nao-kick kick --kick FILE` replays) for an action.
    #[pyo3(signature = (action, name="python_kick", source="nao_kick Python"))]
    fn kick_file(
        &self,
        action: PyReadonlyArray1<'_, f64>,
        name: &str,
        source: &str,
    ) -> PyResult<String> {
        let f = self
            .env
            .lock()
            .expect("env lock")
            .kick_file_for(&action.as_array().to_vec(), name, source)
            .map_err(to_py)?;
        toml::to_string(&f).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    fn __getstate__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.options.to_dict(py)
    }

    fn __getnewargs_ex__<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, pyo3::types::PyTuple>, Bound<'py, PyDict>)> {
        Ok((pyo3::types::PyTuple::empty(py), self.options.to_dict(py)?))
    }

    fn __setstate__(&mut self, _state: &Bound<'_, PyDict>) -> PyResult<()> {
        // rebuilt from the options by __getnewargs_ex__ already
        Ok(())
    }
}

/// Many episodes in parallel in Rust (one env per thread), with the GIL released.
#[pyclass(module = "nao_kick._core")]
pub struct RustBatchEvaluator {
    batch: BatchEvaluator,
    options: Options,
    context: KickContext,
}

#[pymethods]
impl RustBatchEvaluator {
    #[new]
    #[pyo3(signature = (threads=2, **options))]
    fn new(threads: usize, options: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let options = Options::from_dict(options)?;
        let cfg = options.config()?;
        let context = cfg.context;
        let batch = BatchEvaluator::new(cfg, threads).map_err(to_py)?;
        Ok(RustBatchEvaluator {
            batch,
            options,
            context,
        })
    }

    /// Action length.
    #[getter]
    fn action_dim(&self) -> usize {
        self.batch.action_dim()
    }

    /// Worker threads.
    #[getter]
    fn threads(&self) -> usize {
        self.batch.threads()
    }

    /// The options it was built from.
    fn options<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.options.to_dict(py)
    }

    /// One kick per row of `actions` [N, D]; episode i is seeded from (seed, i). Returns
    /// (rewards [N], infos). `ball_offset_m` / `speed` override the context for the batch.
    #[pyo3(signature = (actions, seed, ball_offset_m=None, speed=None))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, f64>,
        seed: u64,
        ball_offset_m: Option<(f64, f64)>,
        speed: Option<f64>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyList>)> {
        if actions.ndim() != 2 {
            return Err(PyValueError::new_err("actions must be a 2-D array [N, D]"));
        }
        let xs = rows(&actions);
        let ctx = (ball_offset_m.is_some() || speed.is_some())
            .then(|| self.context.overridden(ball_offset_m, speed));
        let batch = &self.batch;
        let results = py
            .detach(move || batch.evaluate_in(&xs, seed, ctx))
            .map_err(to_py)?;
        let rewards: Vec<f64> = results.iter().map(|r| r.reward).collect();
        let infos = PyList::empty(py);
        for r in &results {
            let d = info_dict(py, r)?;
            d.set_item("wall_seconds", r.info.wall_seconds)?;
            infos.append(d)?;
        }
        Ok((rewards.into_pyarray(py), infos))
    }
}

fn cma_err(e: nao_kick_optim::OptimError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// CMA-ES (the Rust implementation, pycma defaults) with ask/tell, minimising.
#[pyclass(module = "nao_kick._core", name = "CMAES")]
pub struct PyCmaes {
    inner: Mutex<CmaEs>,
    pending: Mutex<Option<Vec<Vec<f64>>>>,
}

#[pymethods]
impl PyCmaes {
    #[new]
    #[pyo3(signature = (x0, sigma0, seed=1, popsize=None, bounds=None, max_fevals=None, ftarget=None))]
    fn new(
        x0: PyReadonlyArray1<'_, f64>,
        sigma0: f64,
        seed: u64,
        popsize: Option<usize>,
        bounds: Option<(Vec<f64>, Vec<f64>)>,
        max_fevals: Option<usize>,
        ftarget: Option<f64>,
    ) -> PyResult<Self> {
        let opts = CmaOptions {
            seed,
            lambda: popsize,
            bounds,
            max_fevals,
            ftarget,
            ..Default::default()
        };
        let c = CmaEs::new(&x0.as_array().to_vec(), sigma0, opts).map_err(cma_err)?;
        Ok(PyCmaes {
            inner: Mutex::new(c),
            pending: Mutex::new(None),
        })
    }

    /// The next generation's candidates [λ, n].
    fn ask<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let xs = self.inner.lock().expect("lock").ask();
        let a = PyArray2::from_vec2(py, &xs).map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        *self.pending.lock().expect("lock") = Some(xs);
        Ok(a)
    }

    /// Their values (lower is better), in the order asked.
    fn tell(&self, values: PyReadonlyArray1<'_, f64>) -> PyResult<()> {
        if self.pending.lock().expect("lock").take().is_none() {
            return Err(PyValueError::new_err("tell() without a preceding ask()"));
        }
        self.inner
            .lock()
            .expect("lock")
            .tell(&values.as_array().to_vec())
            .map_err(cma_err)
    }

    /// Why the run stopped, or None.
    fn stop(&self) -> Option<String> {
        self.inner
            .lock()
            .expect("lock")
            .stop()
            .map(|r| r.to_string())
    }

    /// Best solution so far and its value.
    fn best<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f64>>, f64) {
        let c = self.inner.lock().expect("lock");
        let (x, f) = c.best();
        (x.to_vec().into_pyarray(py), f)
    }

    /// Current mean.
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.lock().expect("lock").mean().into_pyarray(py)
    }

    /// Current step size.
    #[getter]
    fn sigma(&self) -> f64 {
        self.inner.lock().expect("lock").sigma()
    }

    /// Completed generations.
    #[getter]
    fn generation(&self) -> usize {
        self.inner.lock().expect("lock").generation()
    }

    /// Evaluations told.
    #[getter]
    fn evaluations(&self) -> usize {
        self.inner.lock().expect("lock").evaluations()
    }

    /// The full state as JSON (the format of the command line's checkpoints).
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string(&*self.inner.lock().expect("lock"))
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// Restores a state written by `to_json`.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let c: CmaEs = serde_json::from_str(text)
            .map_err(|e| PyValueError::new_err(format!("not a CMA-ES state: {e}")))?;
        Ok(PyCmaes {
            inner: Mutex::new(c),
            pending: Mutex::new(None),
        })
    }
}

/// PI^BB / PI²-CMA (the Rust implementation) with ask/tell, minimising.
#[pyclass(module = "nao_kick._core", name = "PIBB")]
pub struct PyPibb {
    inner: Mutex<Pibb>,
}

#[pymethods]
impl PyPibb {
    #[new]
    #[pyo3(signature = (x0, sigma0, seed=1, population=10, eliteness=10.0, learning_rate=1.0, min_std=0.0))]
    fn new(
        x0: PyReadonlyArray1<'_, f64>,
        sigma0: f64,
        seed: u64,
        population: usize,
        eliteness: f64,
        learning_rate: f64,
        min_std: f64,
    ) -> PyResult<Self> {
        let opts = PibbOptions {
            seed,
            population,
            eliteness,
            covariance: CovarianceUpdate::Adapt { learning_rate },
            min_std,
            ..Default::default()
        };
        let p = Pibb::new(&x0.as_array().to_vec(), sigma0, opts).map_err(cma_err)?;
        Ok(PyPibb {
            inner: Mutex::new(p),
        })
    }

    /// The next generation's samples [population, n].
    fn ask<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let xs = self.inner.lock().expect("lock").ask();
        PyArray2::from_vec2(py, &xs).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// Their costs, in the order asked.
    fn tell(&self, costs: PyReadonlyArray1<'_, f64>) -> PyResult<()> {
        self.inner
            .lock()
            .expect("lock")
            .tell(&costs.as_array().to_vec())
            .map_err(cma_err)
    }

    /// Best sample so far and its cost.
    fn best<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray1<f64>>, f64) {
        let p = self.inner.lock().expect("lock");
        let (x, f) = p.best();
        (x.to_vec().into_pyarray(py), f)
    }

    /// Current mean.
    fn mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.lock().expect("lock").mean().into_pyarray(py)
    }

    /// Completed generations.
    #[getter]
    fn generation(&self) -> usize {
        self.inner.lock().expect("lock").generation()
    }
}

/// The seed of episode `index` of a batch seeded `seed` (generation `generation`), as the Rust
/// batch evaluator derives it.
#[pyfunction]
#[pyo3(signature = (seed, generation, index))]
fn evaluation_seed(seed: u64, generation: u64, index: u64) -> u64 {
    nao_kick_optim::seed::evaluation_seed(seed, generation, index)
}

/// The extension module.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(evaluation_seed, m)?)?;
    m.add_class::<RustKickEnv>()?;
    m.add_class::<RustBatchEvaluator>()?;
    m.add_class::<PyCmaes>()?;
    m.add_class::<PyPibb>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
