//! The native half of the Python package `ctls`: the radar estimator and
//! the structured CTLS solver behind PyO3. The Python modules in
//! `python/ctls/` hold the documented API; this module takes and returns
//! JSON text and contiguous `float64` arrays, which those wrappers check
//! and convert, and releases the GIL around every solve.

use std::panic::{AssertUnwindSafe, catch_unwind};

mod topython;

use ctls_core::{
    CtlsSolver, LinearBlocks, LinearCtls, NoiseMatrix, ParameterLayout, SolverOptions, Storage,
    StructureMatrix, Termination, Weighting, Workspace,
};
use ctls_radar::command::{
    self, CommandError, CommandErrorKind, LocateSettings, Locator, SimulateSettings, Word,
};
use ctls_radar::io::{self as json, ResultJson as LocateResult};
use ctls_radar::{AngleBias, BiasModel, Case, RangeBias, locate_in};
use numpy::ndarray::Array;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyBytes, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use rayon::prelude::*;

// The estimators allocate many small vectors; mimalloc serves them
// faster, as in the command-line tool.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

pyo3::create_exception!(
    ctls,
    NotIdentifiable,
    PyValueError,
    "The case is valid but does not determine its answer: too few measurements, a degenerate geometry, or a mirror image that fits almost as well."
);

fn py_error(e: CommandError) -> PyErr {
    match e.kind() {
        CommandErrorKind::NotIdentifiable => NotIdentifiable::new_err(e.message().to_string()),
        CommandErrorKind::InvalidInput => PyValueError::new_err(e.message().to_string()),
    }
}

fn invalid(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// A panic's message, for the exception that replaces it.
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into());
    format!("internal error (please report): {what}")
}

/// Keyword options (a dict, or none) read into the settings type that
/// declares them for every surface: unknown names and bad values get the
/// command line's sentences, naming the keyword.
fn settings<T: serde::de::DeserializeOwned + Default>(options: Option<&Bound<'_, PyDict>>) -> PyResult<T> {
    let Some(options) = options.filter(|o| !o.is_empty()) else {
        return Ok(T::default());
    };
    let text = case_text(options.as_any()).map_err(invalid)?;
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| invalid(e.to_string()))?;
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner().to_string();
        if let Some(rest) = inner.strip_prefix("unknown field") {
            invalid(format!("unknown option{rest}"))
        } else if path == "." || path.is_empty() {
            invalid(inner)
        } else {
            invalid(format!("{path}: {inner}"))
        }
    })
}

fn locator(settings: &LocateSettings) -> PyResult<Locator> {
    Locator::new(settings).map_err(|e| invalid(e.message().replace("--loss-scale", "loss_scale")))
}

/// One case solved; a panic becomes an error.
fn locate_one(locator: &Locator, text: &str, workspace: &mut Workspace) -> Result<LocateResult, CaseFailure> {
    match catch_unwind(AssertUnwindSafe(|| locator.locate(text, workspace))) {
        Ok(Ok(located)) => Ok(located.result),
        Ok(Err(e)) => Err(CaseFailure::Invalid(e)),
        Err(payload) => Err(CaseFailure::Panic(panic_message(payload.as_ref()))),
    }
}

enum CaseFailure {
    Invalid(CommandError),
    Panic(String),
}

impl CaseFailure {
    fn into_py(self) -> PyErr {
        match self {
            Self::Invalid(e) => py_error(e),
            Self::Panic(m) => PyRuntimeError::new_err(m),
        }
    }

    fn message(&self) -> &str {
        match self {
            Self::Invalid(e) => e.message(),
            Self::Panic(m) => m,
        }
    }
}

fn to_python<'py, T: serde::Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    to_python_with(&mut topython::Keys::new(py), value)
}

/// [`to_python`] with the field names of earlier results.
fn to_python_with<'py, T: serde::Serialize>(
    keys: &mut topython::Keys<'py>,
    value: &T,
) -> PyResult<Bound<'py, PyAny>> {
    topython::to_python(keys, value)
        .map_err(|e| PyRuntimeError::new_err(format!("cannot convert the result: {e}")))
}

/// locate(case, ...) -> dict: one case (a dict or its JSON text) in, the
/// result document out.
#[pyfunction]
#[pyo3(signature = (case, **options))]
fn locate<'py>(
    py: Python<'py>,
    case: &Bound<'py, PyAny>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let settings: LocateSettings = settings(options)?;
    let locator = locator(&settings)?;
    let text = case_text(case).map_err(invalid)?;
    let result = py
        .detach(|| locate_one(&locator, &text, &mut Workspace::new()))
        .map_err(CaseFailure::into_py)?;
    to_python(py, &result)
}

/// locate_batch(cases, jobs, ...) -> list[dict]: many cases in parallel,
/// in input order, an `{"error": ...}` document in place of a bad one.
#[pyfunction]
#[pyo3(signature = (cases, jobs=None, **options))]
fn locate_batch<'py>(
    py: Python<'py>,
    cases: &Bound<'py, PyAny>,
    jobs: Option<usize>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyList>> {
    let settings: LocateSettings = settings(options)?;
    let locator = locator(&settings)?;
    let pool = match jobs {
        Some(0) => return Err(invalid("jobs: must be at least 1")),
        Some(n) => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| PyRuntimeError::new_err(format!("cannot start {n} worker threads: {e}")))?,
        ),
        None => None,
    };
    let items: Vec<Bound<'py, PyAny>> = cases
        .try_iter()
        .map_err(|_| PyTypeError::new_err("cases: expected an iterable of cases"))?
        .collect::<PyResult<_>>()?;
    // A pipeline of chunks: while the workers solve chunk k (the GIL
    // released), this thread writes chunk k + 1 as JSON and turns chunk
    // k − 1's results into Python objects, so that neither conversion
    // waits for the solves or the solves for it.
    let chunks: Vec<&[Bound<'py, PyAny>]> = items.chunks(BATCH_CHUNK).collect();
    let texts_of = |chunk: Option<&&[Bound<'py, PyAny>]>| -> Vec<Result<String, String>> {
        chunk.map_or_else(Vec::new, |c| c.iter().map(case_text).collect())
    };
    let mut keys = topython::Keys::new(py);
    let out = PyList::empty(py);
    let mut texts = texts_of(chunks.first());
    let mut solved: Vec<Result<LocateResult, String>> = Vec::new();
    for k in 0..chunks.len() {
        let (locator, pool) = (&locator, &pool);
        let (results, next) = std::thread::scope(|scope| -> PyResult<_> {
            let current = &texts;
            let workers = scope.spawn(move || solve_texts(locator, current, pool.as_ref()));
            let next = texts_of(chunks.get(k + 1));
            for r in solved.drain(..) {
                out.append(converted(&mut keys, py, &r)?)?;
            }
            let results = py
                .detach(move || workers.join())
                .map_err(|payload| PyRuntimeError::new_err(panic_message(payload.as_ref())))?;
            Ok((results, next))
        })?;
        solved = results;
        texts = next;
    }
    for r in &solved {
        out.append(converted(&mut keys, py, r)?)?;
    }
    Ok(out)
}

/// Cases solved per step of `locate_batch`'s pipeline: enough to keep the
/// workers busy, few enough that the first and last conversions, which
/// nothing overlaps, stay short.
const BATCH_CHUNK: usize = 128;

/// One chunk solved on the workers.
fn solve_texts(
    locator: &Locator,
    texts: &[Result<String, String>],
    pool: Option<&rayon::ThreadPool>,
) -> Vec<Result<LocateResult, String>> {
    let work = || {
        texts
            .par_iter()
            .map_init(Workspace::new, |workspace, text| match text {
                Ok(text) => locate_one(locator, text, workspace).map_err(|f| f.message().to_string()),
                Err(e) => Err(e.clone()),
            })
            .collect()
    };
    match pool {
        Some(pool) => pool.install(work),
        None => work(),
    }
}

/// A result, or the `{"error": ...}` dict in its place.
fn converted<'py>(
    keys: &mut topython::Keys<'py>,
    py: Python<'py>,
    r: &Result<LocateResult, String>,
) -> PyResult<Bound<'py, PyAny>> {
    match r {
        Ok(result) => to_python_with(keys, result),
        Err(msg) => error_dict(py, msg),
    }
}

fn error_dict<'py>(py: Python<'py>, msg: &str) -> PyResult<Bound<'py, PyAny>> {
    let d = PyDict::new(py);
    d.set_item("error", msg)?;
    Ok(d.into_any())
}

/// A case's JSON text: a `str` or `bytes` as given, any other object
/// written as JSON (dicts in their order, NumPy arrays and scalars as
/// lists and numbers).
fn case_text(case: &Bound<'_, PyAny>) -> Result<String, String> {
    if let Ok(s) = case.cast::<PyString>() {
        return s
            .to_cow()
            .map(|c| c.into_owned())
            .map_err(|e| format!("input: {e}"));
    }
    if let Ok(b) = case.cast::<PyBytes>() {
        return String::from_utf8(b.as_bytes().to_vec())
            .map_err(|e| format!("input: the case is not UTF-8 ({e})"));
    }
    let mut out = Vec::with_capacity(4096);
    let mut path = Vec::new();
    write_json(case, &mut out, &mut path, 0).map_err(|msg| {
        let at: String = path
            .iter()
            .rev()
            .map(|p: &PathSegment| match p {
                PathSegment::Key(k) => format!(".{k}"),
                PathSegment::Index(i) => format!("[{i}]"),
            })
            .collect();
        match at.strip_prefix('.') {
            Some(at) => format!("{at}: {msg}"),
            None if at.is_empty() => format!("case: {msg}"),
            None => format!("case{at}: {msg}"),
        }
    })?;
    String::from_utf8(out).map_err(|e| format!("input: {e}"))
}

enum PathSegment {
    Key(String),
    Index(usize),
}

/// Deeper than any case: a self-referencing list is refused, not followed.
const MAX_DEPTH: usize = 64;

/// Writes `obj` as JSON; on an error `path` holds where, innermost first.
fn write_json(
    obj: &Bound<'_, PyAny>,
    out: &mut Vec<u8>,
    path: &mut Vec<PathSegment>,
    depth: usize,
) -> Result<(), String> {
    if depth > MAX_DEPTH {
        return Err(format!("nested deeper than {MAX_DEPTH} levels"));
    }
    // The exact built-in types first: a pointer comparison each, where a
    // subclass test is a call into the interpreter under the stable ABI.
    if let Ok(f) = obj.cast_exact::<PyFloat>() {
        write_float(f.value(), out)
    } else if let Ok(l) = obj.cast_exact::<PyList>() {
        write_seq(l.iter(), out, path, depth)
    } else if let Ok(d) = obj.cast_exact::<PyDict>() {
        write_dict(d, out, path, depth)
    } else if let Ok(s) = obj.cast_exact::<PyString>() {
        write_str(s, out)
    } else if let Ok(i) = obj.cast_exact::<PyInt>() {
        write_int(i, out)
    } else if obj.is_none() {
        out.extend_from_slice(b"null");
        Ok(())
    } else if let Ok(b) = obj.cast::<PyBool>() {
        out.extend_from_slice(if b.is_true() { b"true" } else { b"false" });
        Ok(())
    } else if let Ok(i) = obj.cast::<PyInt>() {
        write_int(i, out)
    } else if let Ok(f) = obj.cast::<PyFloat>() {
        write_float(f.value(), out)
    } else if let Ok(s) = obj.cast::<PyString>() {
        write_str(s, out)
    } else if let Ok(d) = obj.cast::<PyDict>() {
        write_dict(d, out, path, depth)
    } else if let Ok(l) = obj.cast::<PyList>() {
        write_seq(l.iter(), out, path, depth)
    } else if let Ok(t) = obj.cast::<PyTuple>() {
        write_seq(t.iter(), out, path, depth)
    } else if let Ok(tolist) = obj.getattr("tolist") {
        // A NumPy array or scalar: its Python value.
        let value = tolist.call0().map_err(|e| e.to_string())?;
        write_json(&value, out, path, depth + 1)
    } else {
        let name = obj
            .get_type()
            .name()
            .map_or_else(|_| "?".to_string(), |n| n.to_string());
        Err(format!("a {name} is not a JSON value"))
    }
}

fn write_float(v: f64, out: &mut Vec<u8>) -> Result<(), String> {
    if !v.is_finite() {
        return Err(format!("must be a finite number, got {v}"));
    }
    serde_json::to_writer(&mut *out, &v).map_err(|e| e.to_string())
}

fn write_int(i: &Bound<'_, PyInt>, out: &mut Vec<u8>) -> Result<(), String> {
    match i.extract::<i64>() {
        Ok(v) => out.extend_from_slice(v.to_string().as_bytes()),
        Err(_) => match i.extract::<u64>() {
            Ok(v) => out.extend_from_slice(v.to_string().as_bytes()),
            Err(_) => return Err("an integer too large for a JSON number".into()),
        },
    }
    Ok(())
}

fn write_str(s: &Bound<'_, PyString>, out: &mut Vec<u8>) -> Result<(), String> {
    let s = s.to_cow().map_err(|e| e.to_string())?;
    serde_json::to_writer(&mut *out, &*s).map_err(|e| e.to_string())
}

fn write_dict(
    d: &Bound<'_, PyDict>,
    out: &mut Vec<u8>,
    path: &mut Vec<PathSegment>,
    depth: usize,
) -> Result<(), String> {
    out.push(b'{');
    for (n, (k, v)) in d.iter().enumerate() {
        if n > 0 {
            out.push(b',');
        }
        let key = k
            .cast::<PyString>()
            .map_err(|_| "keys must be strings".to_string())?
            .to_cow()
            .map_err(|e| e.to_string())?;
        serde_json::to_writer(&mut *out, &*key).map_err(|e| e.to_string())?;
        out.push(b':');
        write_json(&v, out, path, depth + 1).inspect_err(|_| path.push(PathSegment::Key(key.to_string())))?;
    }
    out.push(b'}');
    Ok(())
}

fn write_seq<'py>(
    items: impl Iterator<Item = Bound<'py, PyAny>>,
    out: &mut Vec<u8>,
    path: &mut Vec<PathSegment>,
    depth: usize,
) -> Result<(), String> {
    out.push(b'[');
    for (n, item) in items.enumerate() {
        if n > 0 {
            out.push(b',');
        }
        write_json(&item, out, path, depth + 1).inspect_err(|_| path.push(PathSegment::Index(n)))?;
    }
    out.push(b']');
    Ok(())
}

/// simulate(**options) -> str: what `ctls-radar simulate` writes.
#[pyfunction]
#[pyo3(signature = (**options))]
fn simulate(options: Option<&Bound<'_, PyDict>>) -> PyResult<String> {
    let s: SimulateSettings = settings(options)?;
    command::simulate(&s).map_err(py_error)
}

/// option_defaults() -> dict: every option of `locate` and `simulate`
/// with its default, from the one declaration the command line reads.
#[pyfunction]
fn option_defaults<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
    #[derive(serde::Serialize)]
    struct Defaults {
        locate: LocateSettings,
        simulate: SimulateSettings,
    }
    to_python(
        py,
        &Defaults {
            locate: LocateSettings::default(),
            simulate: SimulateSettings::default(),
        },
    )
}

/// crlb(case) -> dict: the bound of a case with its `truth`.
#[pyfunction]
fn crlb<'py>(py: Python<'py>, case: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let text = case_text(case).map_err(invalid)?;
    let bound = py.detach(|| command::crlb(&text)).map_err(py_error)?;
    to_python(py, &bound)
}

fn slice<'a>(name: &str, a: &'a PyReadonlyArray1<'_, f64>) -> PyResult<&'a [f64]> {
    a.as_slice()
        .map_err(|_| invalid(format!("{name}: must be C-contiguous")))
}

fn slice2<'a>(
    name: &str,
    a: &'a PyReadonlyArray2<'_, f64>,
    cols: Option<usize>,
) -> PyResult<(&'a [f64], usize)> {
    let shape = a.shape();
    if let Some(c) = cols
        && shape[1] != c
    {
        return Err(invalid(format!(
            "{name}: expected {c} columns, got shape {shape:?}"
        )));
    }
    let s = a
        .as_slice()
        .map_err(|_| invalid(format!("{name}: must be C-contiguous")))?;
    Ok((s, shape[1]))
}

/// locate_arrays(...) -> dict: a planar case from arrays, solved without
/// JSON; the numbers are those `locate` writes for the same case.
#[pyfunction]
#[pyo3(signature = (receiver, transmitters, azimuth, bistatic_range, azimuth_std, range_std,
    azimuth_bias="per_target", range_bias="per_transmitter", **options))]
fn locate_arrays<'py>(
    py: Python<'py>,
    receiver: PyReadonlyArray1<'py, f64>,
    transmitters: PyReadonlyArray2<'py, f64>,
    azimuth: PyReadonlyArray1<'py, f64>,
    bistatic_range: PyReadonlyArray2<'py, f64>,
    azimuth_std: f64,
    range_std: f64,
    azimuth_bias: &str,
    range_bias: &str,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let settings: LocateSettings = settings(options)?;
    let locator = locator(&settings)?;
    let receiver = slice("receiver", &receiver)?;
    if receiver.len() != 2 {
        return Err(invalid(format!(
            "receiver: expected 2 coordinates, got {}",
            receiver.len()
        )));
    }
    let (tx, _) = slice2("transmitters", &transmitters, Some(2))?;
    let az = slice("azimuth", &azimuth)?;
    let (u, m) = slice2("bistatic_range", &bistatic_range, None)?;
    let np = az.len();
    if bistatic_range.shape()[0] != np || m != tx.len() / 2 {
        return Err(invalid(format!(
            "bistatic_range: expected shape ({np}, {}) (targets × transmitters), got {:?}",
            tx.len() / 2,
            bistatic_range.shape()
        )));
    }
    let azimuth_model = match azimuth_bias {
        "per_target" => AngleBias::PerTarget,
        "common" => AngleBias::Common,
        "none" => AngleBias::None,
        other => {
            return Err(invalid(format!(
                "azimuth_bias: expected per_target, common or none, got {other:?}"
            )));
        }
    };
    let range_model = match range_bias {
        "per_transmitter" => RangeBias::PerTransmitter,
        "none" => RangeBias::None,
        other => {
            return Err(invalid(format!(
                "range_bias: expected per_transmitter or none, got {other:?}"
            )));
        }
    };
    let model = BiasModel::new(azimuth_model, range_model);
    let receiver = [receiver[0], receiver[1]];
    let tx: Vec<[f64; 2]> = tx.chunks_exact(2).map(|q| [q[0], q[1]]).collect();
    let ranges: Vec<Vec<f64>> = u.chunks_exact(m.max(1)).map(<[f64]>::to_vec).collect();
    let outcome = py.detach(|| {
        catch_unwind(AssertUnwindSafe(|| -> Result<_, CommandError> {
            let obs = Case::planar(receiver, &tx, az, &ranges, (azimuth_std, range_std), model)?;
            let est = locate_in(&obs, locator.options(), &mut Workspace::new())?;
            let ids = vec![None; obs.target_count()];
            Ok(json::result_json(
                &obs,
                &ids,
                &est,
                &json::Presentation::default(),
                false,
            ))
        }))
    });
    let result = match outcome {
        Ok(r) => r.map_err(py_error)?,
        Err(payload) => return Err(PyRuntimeError::new_err(panic_message(payload.as_ref()))),
    };
    let positions: Vec<f64> = result
        .targets
        .iter()
        .flat_map(|t| t.position.iter().copied())
        .collect();
    let covariance: Vec<f64> = result
        .targets
        .iter()
        .flat_map(|t| t.covariance.concat())
        .collect();
    let d = result.diagnostics;
    let out = PyDict::new(py);
    let shaped = |v: Vec<f64>, shape: &[usize]| -> PyResult<_> {
        Array::from_shape_vec(shape.to_vec(), v)
            .map(|a| a.into_pyarray(py))
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
    };
    out.set_item("positions", shaped(positions, &[np, 2])?)?;
    out.set_item("covariance", shaped(covariance, &[np, 2, 2])?)?;
    out.set_item(
        "azimuth_bias",
        result
            .targets
            .iter()
            .map(|t| t.azimuth_bias)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    // Every transmitter of a regular case has range sums: no nulls.
    let present = |v: Vec<Option<f64>>| v.into_iter().map(|b| b.unwrap_or(0.0)).collect::<Vec<_>>();
    out.set_item("range_bias", present(result.range_bias).into_pyarray(py))?;
    out.set_item("azimuth_bias_std", d.azimuth_bias_std.into_pyarray(py))?;
    out.set_item("range_bias_std", present(d.range_bias_std).into_pyarray(py))?;
    out.set_item("converged", d.converged)?;
    out.set_item("iterations", d.iterations)?;
    out.set_item("cost", d.cost)?;
    out.set_item("degrees_of_freedom", d.degrees_of_freedom)?;
    out.set_item("estimator", d.estimator)?;
    Ok(out)
}

/// One structure matrix as COO triplets.
type Triplets<'py> = (
    usize,
    usize,
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, f64>,
);

fn structure(j: usize, (rows, cols, r, c, v): &Triplets<'_>) -> PyResult<StructureMatrix> {
    let name = format!("F[{j}]");
    let r = r
        .as_slice()
        .map_err(|_| invalid(format!("{name}: rows must be C-contiguous")))?;
    let c = c
        .as_slice()
        .map_err(|_| invalid(format!("{name}: columns must be C-contiguous")))?;
    let v = slice(&name, v)?;
    if r.len() != v.len() || c.len() != v.len() {
        return Err(invalid(format!(
            "{name}: rows, columns and values differ in length"
        )));
    }
    let index = |i: i64, what: &str| {
        usize::try_from(i).map_err(|_| invalid(format!("{name}: negative {what} index {i}")))
    };
    let entries = r
        .iter()
        .zip(c)
        .zip(v)
        .map(|((&i, &k), &x)| Ok((index(i, "row")?, index(k, "column")?, x)))
        .collect::<PyResult<Vec<_>>>()?;
    StructureMatrix::from_triplets(*rows, *cols, entries).map_err(|e| invalid(format!("{name}: {e}")))
}

fn termination_name(t: Termination) -> String {
    match t {
        Termination::GradientTolerance => "gradient_tolerance".into(),
        Termination::StepTolerance => "step_tolerance".into(),
        Termination::CostTolerance => "cost_tolerance".into(),
        Termination::MaxIterations => "max_iterations".into(),
        Termination::LinearSolve => "linear_solve".into(),
        Termination::Diverged => "diverged".into(),
        Termination::NumericalBreakdown(b) => format!("numerical_breakdown: {b:?}"),
    }
}

/// A `LinearCtls` from NumPy arrays: `H`, `Z`, the structure matrices'
/// triplets and `Q` (its diagonal, a dense matrix, or neither: identity);
/// `what` names it in errors.
fn linear_ctls<'py>(
    what: &str,
    h: &PyReadonlyArray2<'py, f64>,
    z: &PyReadonlyArray1<'py, f64>,
    f: &[Triplets<'py>],
    q_diagonal: Option<&PyReadonlyArray1<'py, f64>>,
    q_dense: Option<&PyReadonlyArray2<'py, f64>>,
) -> PyResult<LinearCtls> {
    let named = |e: PyErr| -> PyErr {
        if what.is_empty() {
            e
        } else {
            invalid(format!("{what}: {e}"))
        }
    };
    let (hs, l) = slice2("H", h, None).map_err(named)?;
    let n = h.shape()[0];
    let hm = faer::Mat::from_fn(n, l, |i, j| hs[i * l + j]);
    let z = slice("z", z).map_err(named)?.to_vec();
    let f = f
        .iter()
        .enumerate()
        .map(|(j, t)| structure(j, t))
        .collect::<PyResult<Vec<_>>>()
        .map_err(named)?;
    let k = f.first().map_or(0, StructureMatrix::ncols);
    let q = match (q_diagonal, q_dense) {
        (Some(_), Some(_)) => return Err(named(invalid("Q: give a diagonal or a dense matrix, not both"))),
        (Some(d), None) => NoiseMatrix::Diagonal(slice("Q", d).map_err(named)?.to_vec()),
        (None, Some(m)) => {
            let (s, c) = slice2("Q", m, None).map_err(named)?;
            NoiseMatrix::Dense(faer::Mat::from_fn(m.shape()[0], c, |i, j| s[i * c + j]))
        }
        (None, None) => NoiseMatrix::scaled_identity(k, 1.0),
    };
    LinearCtls::new(hm, z, f, q).map_err(|e| named(invalid(e.to_string())))
}

/// The solver options of `solve` and `solve_blocks`.
fn structured_options(
    weighting: &str,
    storage: &str,
    max_iterations: Option<usize>,
    covariance: bool,
) -> PyResult<SolverOptions> {
    let mut options = SolverOptions::default();
    options.weighting = Weighting::from_word(weighting).map_err(|e| invalid(format!("weighting: {e}")))?;
    options.storage = match storage {
        "auto" => Storage::Auto,
        "dense" => Storage::Dense,
        "sparse" => Storage::Sparse,
        "separable" => Storage::Separable,
        "blocks" => Storage::Blocks,
        other => {
            return Err(invalid(format!(
                "storage: expected one of auto, dense, sparse, separable, blocks, got {other:?}"
            )));
        }
    };
    if let Some(m) = max_iterations {
        options.max_iterations = m;
    }
    options.covariance = covariance;
    Ok(options)
}

/// Runs `solve` off the interpreter's lock, a panic as a `RuntimeError`
/// and a solver error as a `ValueError`, and returns the solution as the
/// dict `ctls.Solution` takes.
fn solution_dict<'py>(
    py: Python<'py>,
    solve: impl FnOnce() -> Result<ctls_core::Solution, ctls_core::CtlsError> + Send,
) -> PyResult<Bound<'py, PyDict>> {
    let outcome = py.detach(|| catch_unwind(AssertUnwindSafe(solve)));
    let solution = match outcome {
        Ok(r) => r.map_err(|e| invalid(e.to_string()))?,
        Err(payload) => return Err(PyRuntimeError::new_err(panic_message(payload.as_ref()))),
    };
    let out = PyDict::new(py);
    out.set_item("x", solution.x.into_pyarray(py))?;
    out.set_item("e", solution.perturbation.into_pyarray(py))?;
    out.set_item("cost", solution.cost)?;
    out.set_item("iterations", solution.report.iterations)?;
    out.set_item("termination", termination_name(solution.report.termination))?;
    out.set_item("converged", solution.report.termination.converged())?;
    match solution.covariance {
        Ok(c) => {
            let d = c.dim();
            let dense: Vec<f64> = (0..d * d).map(|i| c.get(i / d, i % d)).collect();
            out.set_item(
                "covariance",
                Array::from_shape_vec((d, d), dense)
                    .map_err(|e| PyRuntimeError::new_err(e.to_string()))?
                    .into_pyarray(py),
            )?;
            out.set_item("covariance_error", py.None())?;
        }
        Err(e) => {
            out.set_item("covariance", py.None())?;
            out.set_item("covariance_error", e.to_string())?;
        }
    }
    Ok(out)
}

/// solve(H, z, F, ...) -> dict: the classical CTLS problem
/// `(H + [F₁E … F_LE]) X = Z + F_{L+1}E`, `E ~ N(0, Q)`.
#[pyfunction]
#[pyo3(signature = (h, z, f, q_diagonal=None, q_dense=None, x0=None, weighting="ml", storage="auto",
    max_iterations=None, covariance=true))]
fn solve<'py>(
    py: Python<'py>,
    h: PyReadonlyArray2<'py, f64>,
    z: PyReadonlyArray1<'py, f64>,
    f: Vec<Triplets<'py>>,
    q_diagonal: Option<PyReadonlyArray1<'py, f64>>,
    q_dense: Option<PyReadonlyArray2<'py, f64>>,
    x0: Option<PyReadonlyArray1<'py, f64>>,
    weighting: &str,
    storage: &str,
    max_iterations: Option<usize>,
    covariance: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let problem = linear_ctls("", &h, &z, &f, q_diagonal.as_ref(), q_dense.as_ref())?;
    let x0 = x0.map(|x| slice("x0", &x).map(<[f64]>::to_vec)).transpose()?;
    let options = structured_options(weighting, storage, max_iterations, covariance)?;
    solution_dict(py, move || {
        let x0 = match x0 {
            Some(x) => x,
            None => problem.least_squares()?,
        };
        CtlsSolver::new(options)?.solve(&problem, &x0)
    })
}

/// One block of `solve_blocks`: `H`, `Z`, `F`, `Q`'s diagonal or matrix.
type BlockArrays<'py> = (
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray1<'py, f64>,
    Vec<Triplets<'py>>,
    Option<PyReadonlyArray1<'py, f64>>,
    Option<PyReadonlyArray2<'py, f64>>,
);

/// solve_blocks(blocks, shared, x0, ...) -> dict: a CTLS problem whose
/// noise couples the equations of one block only, each block a
/// `LinearCtls` over its own unknowns followed by the `shared` ones.
#[pyfunction]
#[pyo3(signature = (blocks, shared, x0, weighting="ml", max_iterations=None, covariance=true))]
fn solve_blocks<'py>(
    py: Python<'py>,
    blocks: Vec<BlockArrays<'py>>,
    shared: usize,
    x0: PyReadonlyArray1<'py, f64>,
    weighting: &str,
    max_iterations: Option<usize>,
    covariance: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let mut sizes = Vec::with_capacity(blocks.len());
    let mut stated = Vec::with_capacity(blocks.len());
    for (b, (h, z, f, qd, qm)) in blocks.iter().enumerate() {
        let what = format!("blocks[{b}]");
        let columns = h.shape()[1];
        if columns < shared {
            return Err(invalid(format!(
                "{what}: H has {columns} columns, fewer than the {shared} shared unknowns"
            )));
        }
        sizes.push(columns - shared);
        stated.push(linear_ctls(&what, h, z, f, qd.as_ref(), qm.as_ref())?);
    }
    let problem = LinearBlocks::new(ParameterLayout::from_block_sizes(&sizes, shared), stated)
        .map_err(|e| invalid(e.to_string()))?;
    let x0 = slice("x0", &x0)?.to_vec();
    let options = structured_options(weighting, "auto", max_iterations, covariance)?;
    solution_dict(py, move || CtlsSolver::new(options)?.solve_coupled(&problem, &x0))
}

/// The structure builders of ctls-core, as COO triplets `(rows, cols,
/// row_indices, col_indices, values)`.
fn triplets_out(py: Python<'_>, m: &StructureMatrix) -> PyResult<Py<PyAny>> {
    let e = m.entries();
    let rows: Vec<i64> = e.iter().map(|t| t.0 as i64).collect();
    let cols: Vec<i64> = e.iter().map(|t| t.1 as i64).collect();
    let vals: Vec<f64> = e.iter().map(|t| t.2).collect();
    let t = (
        m.nrows(),
        m.ncols(),
        rows.into_pyarray(py),
        cols.into_pyarray(py),
        vals.into_pyarray(py),
    );
    Ok(t.into_pyobject(py)?.into_any().unbind())
}

/// toeplitz(rows, columns, cols, first) -> list of triplets.
#[pyfunction]
fn toeplitz(
    py: Python<'_>,
    rows: usize,
    columns: usize,
    cols: usize,
    first: usize,
) -> PyResult<Vec<Py<PyAny>>> {
    let ms = StructureMatrix::toeplitz(rows, columns, cols, first).map_err(|e| invalid(e.to_string()))?;
    ms.iter().map(|m| triplets_out(py, m)).collect()
}

/// hankel(rows, columns, cols, first) -> list of triplets.
#[pyfunction]
fn hankel(
    py: Python<'_>,
    rows: usize,
    columns: usize,
    cols: usize,
    first: usize,
) -> PyResult<Vec<Py<PyAny>>> {
    let ms = StructureMatrix::hankel(rows, columns, cols, first).map_err(|e| invalid(e.to_string()))?;
    ms.iter().map(|m| triplets_out(py, m)).collect()
}

/// selection(cols, columns) -> triplets.
#[pyfunction]
fn selection(py: Python<'_>, cols: usize, columns: Vec<usize>) -> PyResult<Py<PyAny>> {
    let m = StructureMatrix::selection(cols, &columns).map_err(|e| invalid(e.to_string()))?;
    triplets_out(py, &m)
}

/// shift(rows, cols, offset) -> triplets.
#[pyfunction]
fn shift(py: Python<'_>, rows: usize, cols: usize, offset: usize) -> PyResult<Py<PyAny>> {
    let m = StructureMatrix::shift(rows, cols, offset).map_err(|e| invalid(e.to_string()))?;
    triplets_out(py, &m)
}

/// The module `ctls._native`.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("NotIdentifiable", m.py().get_type::<NotIdentifiable>())?;
    m.add_function(wrap_pyfunction!(locate, m)?)?;
    m.add_function(wrap_pyfunction!(locate_batch, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(crlb, m)?)?;
    m.add_function(wrap_pyfunction!(option_defaults, m)?)?;
    m.add_function(wrap_pyfunction!(locate_arrays, m)?)?;
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(solve_blocks, m)?)?;
    m.add_function(wrap_pyfunction!(toeplitz, m)?)?;
    m.add_function(wrap_pyfunction!(hankel, m)?)?;
    m.add_function(wrap_pyfunction!(selection, m)?)?;
    m.add_function(wrap_pyfunction!(shift, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
