//! The `vctx._vctx` extension: vctx's configuration, extractor and model for Python, over numpy
//! arrays. Frames are read where numpy keeps them (any row stride, no copy) and the GIL is
//! released while features are extracted; errors are `vctx.VctxError` with vctx's message.

use numpy::ndarray::{Array2, ArrayViewD};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};
use std::path::PathBuf;
use vctx::config::{ClusterBorder, Config as RsConfig, Mode};
use vctx::{Backend, Encoding, Frame, Pixels};

create_exception!(
    _vctx,
    VctxError,
    PyValueError,
    "An error of vctx (bad input, model or configuration)."
);

fn err(e: vctx::Error) -> PyErr {
    VctxError::new_err(e.to_string())
}

fn invalid(name: &str, value: impl ToString, accepted: &str) -> PyErr {
    err(vctx::Error::invalid(name, value, accepted))
}

/// A vctx configuration (the TOML form: [features], [classifier], [cluster], [novelty], ...).
#[pyclass(module = "vctx", name = "Config", from_py_object)]
#[derive(Clone)]
struct Config {
    inner: RsConfig,
}

#[pymethods]
impl Config {
    /// The default configuration, or one from TOML text.
    #[new]
    #[pyo3(signature = (toml = None))]
    fn new(toml: Option<&str>) -> PyResult<Self> {
        let inner = match toml {
            Some(t) => RsConfig::from_toml(t, "<toml>").map_err(err)?,
            None => RsConfig::default(),
        };
        Ok(Config { inner })
    }

    /// A configuration file: .toml, or the legacy .cfg form.
    #[staticmethod]
    fn from_file(path: PathBuf) -> PyResult<Self> {
        Ok(Config {
            inner: RsConfig::from_file(&path).map_err(err)?,
        })
    }

    /// The configuration as TOML text.
    fn to_toml(&self) -> String {
        self.inner.to_toml()
    }

    /// Length of a feature vector under this configuration.
    #[getter]
    fn descriptor_len(&self) -> usize {
        vctx::spec::descriptor_len(&self.inner.features)
    }

    /// The feature names (CSV column names of `vctx features`).
    #[getter]
    fn feature_names(&self) -> Vec<String> {
        vctx::spec::feature_names(&self.inner.features)
    }

    fn __repr__(&self) -> String {
        format!("vctx.Config({:?})", self.inner.to_toml())
    }
}

/// A Config, or TOML text for one.
fn config_of(obj: &Bound<'_, PyAny>) -> PyResult<RsConfig> {
    if let Ok(c) = obj.extract::<Config>() {
        return Ok(c.inner);
    }
    if let Ok(t) = obj.extract::<String>() {
        return RsConfig::from_toml(&t, "<toml>").map_err(err);
    }
    Err(invalid(
        "config",
        "of another type",
        "a vctx.Config or TOML text",
    ))
}

/// The pixels of a numpy frame, borrowed: rows contiguous, any row stride. None when the
/// array's layout needs a copy (columns not adjacent, negative strides).
fn borrowed<'a, T>(v: &'a ArrayViewD<'a, T>, channels: usize) -> Option<(&'a [T], usize)> {
    let (shape, strides) = (v.shape(), v.strides());
    let (h, w) = (shape[0], shape[1]);
    let inner_ok = match channels {
        1 => strides[1] == 1 || w == 1,
        c => strides[2] == 1 && strides[1] == c as isize,
    };
    if !inner_ok || strides[0] < 0 || (h > 1 && (strides[0] as usize) < w * channels) {
        return None;
    }
    let stride = if h > 1 {
        strides[0] as usize
    } else {
        w * channels
    };
    let len = stride * (h - 1) + w * channels;
    // SAFETY: every element index < len is inside the array's buffer (its rows are `stride`
    // apart and each holds w·channels contiguous values); the view borrows it for 'a.
    Some((
        unsafe { std::slice::from_raw_parts(v.as_ptr(), len) },
        stride,
    ))
}

/// A frame of an array's pixels (borrowed, or a contiguous copy `hold` when the layout needs one).
fn frame_of<'a, T: Copy + numpy::Element>(
    v: &'a ArrayViewD<'a, T>,
    enc: Encoding,
    hold: &'a mut Vec<T>,
    wrap: impl Fn(&'a [T]) -> Pixels<'a>,
) -> PyResult<Frame<'a>> {
    let ch = enc.channels();
    let shape = v.shape();
    let want_dims = if ch == 1 { 2 } else { 3 };
    if shape.len() != want_dims || (ch > 1 && shape[2] != ch) {
        return Err(invalid(
            "frame shape",
            format!("{shape:?}"),
            &format!("(height, width) for a gray frame, (height, width, {ch}) for {enc}"),
        ));
    }
    let (h, w) = (shape[0], shape[1]);
    let (data, stride) = match borrowed(v, ch) {
        Some(b) => b,
        None => {
            hold.extend(v.iter().copied());
            (&hold[..], w * ch)
        }
    };
    Frame::new(w, h, stride, enc, wrap(data)).map_err(err)
}

// The closures `|s| Pixels::U8(s)` are not redundant: the constructor alone is not general
// enough over the borrow's lifetime for `frame_of`.
#[allow(clippy::redundant_closure)]
/// Calls `f` with the frame of a numpy array: a 2-D gray array (uint8, uint16, float32,
/// float64), or a 3-D uint8 colour array with `encoding` rgb8, bgr8 (OpenCV's), rgba8, bgra8.
fn with_frame<R>(
    arr: &Bound<'_, PyAny>,
    encoding: Option<&str>,
    f: impl FnOnce(&Frame) -> PyResult<R>,
) -> PyResult<R> {
    let enc = |default: Encoding| -> PyResult<Encoding> {
        match encoding {
            None => Ok(default),
            Some(e) => Encoding::parse(e).map_err(err),
        }
    };
    if let Ok(a) = arr.extract::<PyReadonlyArrayDyn<'_, u8>>() {
        let default = if a.ndim() == 3 {
            Encoding::Rgb8
        } else {
            Encoding::Mono8
        };
        let v = a.as_array();
        let mut hold = Vec::new();
        let fr = frame_of(&v, enc(default)?, &mut hold, |s| Pixels::U8(s))?;
        return f(&fr);
    }
    if let Ok(a) = arr.extract::<PyReadonlyArrayDyn<'_, u16>>() {
        let v = a.as_array();
        let mut hold = Vec::new();
        return f(&frame_of(&v, enc(Encoding::Mono16)?, &mut hold, |s| {
            Pixels::U16(s)
        })?);
    }
    if let Ok(a) = arr.extract::<PyReadonlyArrayDyn<'_, f32>>() {
        let v = a.as_array();
        let mut hold = Vec::new();
        return f(&frame_of(&v, enc(Encoding::Mono32F)?, &mut hold, |s| {
            Pixels::F32(s)
        })?);
    }
    if let Ok(a) = arr.extract::<PyReadonlyArrayDyn<'_, f64>>() {
        let v = a.as_array();
        let mut hold = Vec::new();
        return f(&frame_of(&v, enc(Encoding::Mono64F)?, &mut hold, |s| {
            Pixels::F64(s)
        })?);
    }
    let dtype = arr
        .getattr("dtype")
        .map(|d| d.to_string())
        .unwrap_or_else(|_| arr.get_type().to_string());
    Err(invalid(
        "frame",
        format!("an array of {dtype}"),
        "a numpy array of uint8, uint16, float32 or float64",
    ))
}

/// Builds feature vectors from frames, on the CPU (or, when built with the `gpu` feature, the
/// GPU). Build it once, call it per frame.
#[pyclass(module = "vctx", name = "Extractor")]
struct Extractor {
    inner: vctx::Extractor,
    config: RsConfig,
}

#[pymethods]
impl Extractor {
    /// An extractor for `config` (a Config or TOML text): `backend` "cpu", "gpu" or "auto";
    /// `threads` 0 for every core.
    #[new]
    #[pyo3(signature = (config = None, backend = "cpu", threads = 0))]
    fn new(config: Option<&Bound<'_, PyAny>>, backend: &str, threads: usize) -> PyResult<Self> {
        let config = match config {
            Some(c) => config_of(c)?,
            None => RsConfig::default(),
        };
        let backend = match backend {
            "cpu" => Backend::Cpu,
            "gpu" => Backend::Gpu,
            "auto" => Backend::Auto,
            other => return Err(invalid("backend", other, "cpu | gpu | auto")),
        };
        Ok(Extractor {
            inner: vctx::Extractor::new(&config.features, backend, threads).map_err(err)?,
            config,
        })
    }

    /// The feature vector (float64) of one frame: a 2-D array (uint8, uint16, float32,
    /// float64; any strides) or a 3-D uint8 colour array with `encoding` "rgb8" or "bgr8"
    /// (OpenCV's order), "rgba8", "bgra8". 8-bit values are divided by 255, 16-bit by 65535,
    /// colour converted to gray as the image crate does (SPEC §1). The GIL is released.
    #[pyo3(signature = (frame, encoding = None))]
    fn extract<'py>(
        &mut self,
        py: Python<'py>,
        frame: &Bound<'py, PyAny>,
        encoding: Option<&str>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let ex = &mut self.inner;
        let v = with_frame(frame, encoding, |f| {
            py.detach(|| ex.extract(f)).map_err(err)
        })?;
        Ok(v.into_pyarray(py))
    }

    /// Feature vectors (an N x D float64 array) of a list of frames or a 3-D (N, H, W) array,
    /// whole frames spread over the threads.
    #[pyo3(signature = (frames, encoding = None))]
    fn extract_batch<'py>(
        &mut self,
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
        encoding: Option<&str>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let items: Vec<Bound<'py, PyAny>> = match frames.extract::<PyReadonlyArrayDyn<'py, u8>>() {
            Ok(a) if a.ndim() == 3 && encoding.is_none() => {
                frames.try_iter()?.collect::<PyResult<_>>()?
            }
            _ => frames.try_iter()?.collect::<PyResult<_>>()?,
        };
        let d = self.inner.descriptor_len();
        let mut out = Array2::<f64>::zeros((items.len(), d));
        // Frames are converted to planes only when their layout needs it; each keeps its own
        // borrow, so the batch is extracted frame by frame with the GIL released.
        for (i, it) in items.iter().enumerate() {
            let ex = &mut self.inner;
            let v = with_frame(it, encoding, |f| py.detach(|| ex.extract(f)).map_err(err))?;
            out.row_mut(i)
                .assign(&numpy::ndarray::ArrayView1::from(&v[..]));
        }
        Ok(out.into_pyarray(py))
    }

    /// The training samples of one frame under band-shift training (SPEC §9.1): a
    /// (1 + shifts) x D float64 array, row 0 the frame's own vector, row s its view s
    /// half-octaves farther (`shifts` None: the configuration's `classifier.scale_shifts`).
    /// Train them all with the frame's label, as `vctx train` does:
    /// `m.train(v, [label] * len(v))`.
    #[pyo3(signature = (frame, shifts = None, encoding = None))]
    fn extract_shifts<'py>(
        &mut self,
        py: Python<'py>,
        frame: &Bound<'py, PyAny>,
        shifts: Option<usize>,
        encoding: Option<&str>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let k = shifts.unwrap_or(self.config.classifier.scale_shifts as usize);
        let ex = &mut self.inner;
        let views = with_frame(frame, encoding, |f| {
            py.detach(|| ex.extract_shifts(f, k)).map_err(err)
        })?;
        let d = self.inner.descriptor_len();
        let mut out = Array2::<f64>::zeros((views.len(), d));
        for (i, v) in views.iter().enumerate() {
            out.row_mut(i)
                .assign(&numpy::ndarray::ArrayView1::from(&v[..]));
        }
        Ok(out.into_pyarray(py))
    }

    /// Length of a feature vector.
    #[getter]
    fn descriptor_len(&self) -> usize {
        self.inner.descriptor_len()
    }

    /// Whether a frame of the last call had a band without contrast (a constant frame, such
    /// as a black camera frame): its features are finite but say little.
    #[getter]
    fn degenerate(&self) -> bool {
        self.inner.degenerate()
    }

    /// "cpu" or "gpu".
    #[getter]
    fn backend(&self) -> &'static str {
        self.inner.backend_name()
    }

    /// The configuration.
    #[getter]
    fn config(&self) -> Config {
        Config {
            inner: self.config.clone(),
        }
    }
}

/// What `Model.classify` returns: per row the class (or "unknown"), the distances and
/// posteriors to every class and, with `reject`, the novelty statistic and verdict. Read it by
/// attribute (`r.classes[0]`) or by key (`r["classes"][0]`, as a dict).
#[pyclass(module = "vctx", name = "Classification", frozen)]
struct Classification {
    /// Per row: the class name, or "unknown" for a novel row with `reject`.
    #[pyo3(get)]
    classes: Vec<String>,
    /// N x M distances, model class order.
    #[pyo3(get)]
    distances: Py<PyArray2<f64>>,
    /// N x M posteriors, model class order.
    #[pyo3(get)]
    posteriors: Py<PyArray2<f64>>,
    /// With `reject`: per row the novelty statistic (else None).
    #[pyo3(get)]
    novelty: Option<Py<PyArray1<f64>>>,
    /// With `reject`: per row whether it is novel (else None).
    #[pyo3(get)]
    novel: Option<Vec<bool>>,
    /// With `reject`: the novelty threshold (else None).
    #[pyo3(get)]
    threshold: Option<f64>,
    /// The model's class names (the columns of `distances` and `posteriors`).
    #[pyo3(get)]
    names: Vec<String>,
}

const CLASSIFICATION_KEYS: &[&str] = &[
    "classes",
    "distances",
    "posteriors",
    "novelty",
    "novel",
    "threshold",
    "names",
];

#[pymethods]
impl Classification {
    /// The field `key` (KeyError for another key, and for the reject fields without reject).
    fn __getitem__<'py>(slf: &Bound<'py, Self>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        let value = match CLASSIFICATION_KEYS.contains(&key) {
            true => slf.getattr(key)?,
            false => return Err(pyo3::exceptions::PyKeyError::new_err(key.to_string())),
        };
        if value.is_none() {
            return Err(pyo3::exceptions::PyKeyError::new_err(format!(
                "{key} (only with reject=True)"
            )));
        }
        Ok(value)
    }

    /// The keys `__getitem__` answers (the reject fields only with reject).
    fn keys(&self) -> Vec<&'static str> {
        CLASSIFICATION_KEYS
            .iter()
            .copied()
            .filter(|k| {
                self.threshold.is_some() || !matches!(*k, "novelty" | "novel" | "threshold")
            })
            .collect()
    }

    fn __contains__(&self, key: &str) -> bool {
        self.keys().contains(&key)
    }

    /// Rows classified.
    fn __len__(&self) -> usize {
        self.classes.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "vctx.Classification({} rows, classes {:?}{})",
            self.classes.len(),
            self.classes.iter().take(8).collect::<Vec<_>>(),
            self.threshold
                .map_or(String::new(), |t| format!(", threshold {t}"))
        )
    }
}

/// Rows of a 2-D float64 array as feature vectors.
fn rows(x: &PyReadonlyArray2<'_, f64>) -> Vec<Vec<f64>> {
    x.as_array()
        .rows()
        .into_iter()
        .map(|r| r.to_vec())
        .collect()
}

fn mode_of(mode: Option<&str>, model: &vctx::Model) -> PyResult<Mode> {
    match mode {
        None => Ok(model.config.classifier.mode),
        Some(m) => Mode::parse("mode", m).map_err(err),
    }
}

/// A classifier (SPEC §4): sufficient statistics, the Fisher LDA, the novelty test; the same
/// files as the command line's.
#[pyclass(module = "vctx", name = "Model")]
struct Model {
    inner: vctx::Model,
}

#[pymethods]
impl Model {
    /// An empty model for `config` (a Config or TOML text; default: the defaults).
    #[new]
    #[pyo3(signature = (config = None))]
    fn new(config: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let config = match config {
            Some(c) => config_of(c)?,
            None => RsConfig::default(),
        };
        config.validate().map_err(err)?;
        Ok(Model {
            inner: vctx::Model::new(config),
        })
    }

    /// Reads a model file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Model {
            inner: vctx::Model::load(&path).map_err(err)?,
        })
    }

    /// A model from the bytes of a model file (see `to_bytes`).
    #[staticmethod]
    fn from_bytes(data: &[u8]) -> PyResult<Self> {
        Ok(Model {
            inner: vctx::Model::from_bytes(data, std::path::Path::new("<bytes>")).map_err(err)?,
        })
    }

    /// The bytes of a model file (for shipping partial models between processes).
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.to_bytes())
    }

    /// Writes the model file atomically.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        self.inner.save(&path).map_err(err)
    }

    /// The configuration.
    #[getter]
    fn config(&self) -> Config {
        Config {
            inner: self.inner.config.clone(),
        }
    }

    /// Class names, in model order.
    #[getter]
    fn classes(&self) -> Vec<String> {
        self.inner.class_names()
    }

    /// Samples per class, in model order.
    #[getter]
    fn counts(&self) -> Vec<u64> {
        self.inner.stats().classes.iter().map(|c| c.count).collect()
    }

    /// Trains the rows of `features` (N x D float64) into the classes `labels` (N names;
    /// new names create classes). Rows are trained as they are: for band-shift training
    /// (`classifier.scale_shifts`, on by default) train `Extractor.extract_shifts(frame)`'s
    /// rows, as `vctx train` does.
    fn train(&mut self, features: PyReadonlyArray2<'_, f64>, labels: Vec<String>) -> PyResult<()> {
        let x = rows(&features);
        if x.len() != labels.len() {
            return Err(invalid(
                "labels",
                labels.len(),
                &format!("one label per row ({})", x.len()),
            ));
        }
        for (i, (v, l)) in x.iter().zip(&labels).enumerate() {
            self.inner.train(l, v, &format!("row {i}")).map_err(err)?;
        }
        Ok(())
    }

    /// Classifies the rows of `features`: a `Classification` with `classes` (N names;
    /// "unknown" for novel rows with `reject`), `distances` and `posteriors` (N x M, model
    /// order) and, with `reject`, `novelty` (N statistics), `threshold` and `novel` (N
    /// booleans); by attribute or by key.
    #[pyo3(signature = (features, mode = None, reject = false, false_alarm = None))]
    fn classify<'py>(
        &mut self,
        py: Python<'py>,
        features: PyReadonlyArray2<'py, f64>,
        mode: Option<&str>,
        reject: bool,
        false_alarm: Option<f64>,
    ) -> PyResult<Classification> {
        let mode = mode_of(mode, &self.inner)?;
        let mut nov = self.inner.config.novelty.clone();
        if let Some(fa) = false_alarm {
            nov.false_alarm = fa;
            nov.validate().map_err(err)?;
        }
        let names = self.inner.class_names();
        let x = rows(&features);
        let m = names.len();
        let (mut dist, mut post) = (
            Array2::<f64>::zeros((x.len(), m)),
            Array2::<f64>::zeros((x.len(), m)),
        );
        let (mut classes, mut stat, mut novel, mut threshold) =
            (Vec::new(), Vec::new(), Vec::new(), f64::NAN);
        for (i, v) in x.iter().enumerate() {
            let d = self
                .inner
                .classify(v, mode, &format!("row {i}"))
                .map_err(err)?;
            dist.row_mut(i)
                .assign(&numpy::ndarray::ArrayView1::from(&d.distances[..]));
            post.row_mut(i)
                .assign(&numpy::ndarray::ArrayView1::from(&d.posteriors[..]));
            let mut class = names[d.class].clone();
            if reject {
                let t = self
                    .inner
                    .novelty(v, Some(&nov), &format!("row {i}"))
                    .map_err(err)?;
                if t.novel {
                    class = "unknown".into();
                }
                stat.push(t.statistic);
                novel.push(t.novel);
                threshold = t.threshold;
            }
            classes.push(class);
        }
        Ok(Classification {
            classes,
            distances: dist.into_pyarray(py).unbind(),
            posteriors: post.into_pyarray(py).unbind(),
            novelty: reject.then(|| stat.into_pyarray(py).unbind()),
            novel: reject.then_some(novel),
            threshold: reject.then_some(threshold),
            names,
        })
    }

    /// The rows of `features` in the LDA space (N x q).
    fn transform<'py>(
        &mut self,
        py: Python<'py>,
        features: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let x = rows(&features);
        let lda = self.inner.lda().map_err(err)?;
        let z: Vec<Vec<f64>> = x
            .iter()
            .map(|v| lda.transform(v))
            .collect::<vctx::Result<_>>()
            .map_err(err)?;
        let q = z.first().map_or(0, Vec::len);
        let mut out = Array2::<f64>::zeros((z.len(), q));
        for (i, r) in z.iter().enumerate() {
            out.row_mut(i)
                .assign(&numpy::ndarray::ArrayView1::from(&r[..]));
        }
        Ok(out.into_pyarray(py))
    }

    /// Clusters the rows of `features` as a frame stream (SPEC §5, §5.1): a list of dicts
    /// (class, status, new, trained, distance) per row, in order. `border` none, between,
    /// within or novelty (default: the model's); `extra` rows after a founding train into it.
    #[pyo3(signature = (features, border = None, extra = 0, persist = None, false_alarm = None))]
    fn cluster<'py>(
        &mut self,
        py: Python<'py>,
        features: PyReadonlyArray2<'py, f64>,
        border: Option<&str>,
        extra: usize,
        persist: Option<u32>,
        false_alarm: Option<f64>,
    ) -> PyResult<Bound<'py, PyList>> {
        let mut cluster = self.inner.config.cluster.clone();
        if let Some(b) = border {
            cluster.border = ClusterBorder::parse("border", b).map_err(err)?;
        }
        let mut nov = self.inner.config.novelty.clone();
        if let Some(p) = persist {
            nov.persist = p;
        }
        if let Some(fa) = false_alarm {
            nov.false_alarm = fa;
        }
        let mut cl = vctx::Clusterer::new(cluster, nov, extra).map_err(err)?;
        let x = rows(&features);
        let mut decided: Vec<Option<vctx::Decided<usize>>> = vec![None; x.len()];
        for (i, v) in x.into_iter().enumerate() {
            for d in cl
                .push(&mut self.inner, i, v, &format!("row {i}"))
                .map_err(err)?
            {
                vctx::classify::record(&mut decided, d);
            }
        }
        for d in cl.finish() {
            let id = d.id;
            decided[id] = Some(d);
        }
        let names = self.inner.class_names();
        let out = PyList::empty(py);
        for d in decided.into_iter().flatten() {
            let row = PyDict::new(py);
            row.set_item("class", d.class.map(|k| names[k].clone()))?;
            row.set_item("status", d.status.as_str())?;
            row.set_item("new", d.new)?;
            row.set_item("trained", d.trained)?;
            row.set_item("distance", d.distance)?;
            out.append(row)?;
        }
        Ok(out)
    }

    /// Adds another model's statistics (same feature configuration; classes matched by name).
    fn merge(&mut self, other: &Model) -> PyResult<()> {
        self.inner.merge(&other.inner).map_err(err)
    }

    /// Per class: name, count, mean (D) and centred scatter (D x D): the statistics in a form
    /// that does not depend on the shift they are stored about.
    fn statistics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let s = self.inner.stats();
        let d = s.dim();
        let out = PyList::empty(py);
        for c in &s.classes {
            let n = c.count as f64;
            let mean = match c.count {
                0 => vec![0.0; d],
                _ => c.mean(),
            };
            let mut scatter = Array2::<f64>::zeros((d, d));
            for i in 0..d {
                for j in 0..d {
                    let (a, b) = (i.min(j), i.max(j));
                    let r = c.scatter[vctx::classify::stats::packed_index(d, a, b)];
                    scatter[(i, j)] = r - c.sum[i] * c.sum[j] / n.max(1.0);
                }
            }
            let row = PyDict::new(py);
            row.set_item("name", &c.name)?;
            row.set_item("count", c.count)?;
            row.set_item("mean", mean.into_pyarray(py))?;
            row.set_item("scatter", scatter.into_pyarray(py))?;
            out.append(row)?;
        }
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!(
            "vctx.Model({} classes, {} samples, {} features)",
            self.inner.class_names().len(),
            self.inner.stats().total(),
            self.inner.dim()
        )
    }
}

/// The extension module.
/// `vctx.tune`'s engine: scores the documented candidates on (path, label) pairs in time
/// order; returns the report as JSON and the best configuration as TOML (module `tune`).
#[pyfunction]
#[pyo3(signature = (items, objective = "same", folds = 5, budget = None, threads = 0))]
fn _tune(
    py: Python<'_>,
    items: Vec<(PathBuf, String)>,
    objective: &str,
    folds: usize,
    budget: Option<f64>,
    threads: usize,
) -> PyResult<(String, String, String)> {
    use vctx::tune::{Objective, Settings};
    let objective = Objective::parse(objective).map_err(err)?;
    let budget = budget
        .map(|b| vctx::config::check_seconds("budget", b, 0.01))
        .transpose()
        .map_err(err)?;
    let settings = Settings {
        objective,
        folds,
        budget,
        threads,
        ..Settings::default()
    };
    let report = py
        .detach(|| vctx::tune::run(&items, &settings, |_, _| {}))
        .map_err(err)?;
    let json = serde_json::to_string(&report).map_err(|e| VctxError::new_err(e.to_string()))?;
    let best = report.best_toml().map_err(err)?;
    Ok((json, best, report.table()))
}

#[pymodule]
fn _vctx(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(_tune, m)?)?;
    m.add_class::<Config>()?;
    m.add_class::<Extractor>()?;
    m.add_class::<Model>()?;
    m.add_class::<Classification>()?;
    m.add("VctxError", m.py().get_type::<VctxError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
