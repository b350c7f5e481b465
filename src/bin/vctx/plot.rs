//! `vctx plot`: labelled samples on the first two discriminant axes, or (`--distances`) a
//! frame stream's distances to each class with the stable class.

use std::path::PathBuf;
use vctx::app::dataset::{extract_one_each, load_labels};
use vctx::error::{Error, Result};
use vctx::{Backend, Extractor, Model, Stabilizer};

pub struct Args {
    pub model: PathBuf,
    pub labels: Option<PathBuf>,
    pub test: Option<PathBuf>,
    pub distances: bool,
    pub beta: Option<f64>,
    pub output: PathBuf,
    pub images: Vec<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let png = a
        .output
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if !png {
        return Err(Error::invalid(
            "--output",
            a.output.display(),
            "a .png file (the figures are PNG images)",
        ));
    }
    let mut m = Model::load(&a.model)?;
    let mut ex = Extractor::new(&m.config.features, Backend::Cpu, 0)?;
    let names = m.class_names();
    if a.distances {
        if a.images.is_empty() {
            return Err(Error::invalid(
                "images",
                "none",
                "the frames of the stream, in order",
            ));
        }
        let mut stab = match a.beta {
            Some(b) => Stabilizer::new(b)
                .map_err(|_| Error::invalid("--beta", b, "a number 0 < beta <= 1"))?,
            None => m.config.stabilize.stabilizer()?,
        };
        let feats = extract_one_each(&mut ex, &a.images, "plot")?;
        let mode = m.config.classifier.mode;
        let (mut raw, mut filtered, mut stable) = (Vec::new(), Vec::new(), Vec::new());
        for (p, v) in a.images.iter().zip(&feats) {
            let d = m.classify(v, mode, &p.display().to_string())?;
            stable.push(stab.update(&d.distances));
            filtered.push(stab.filtered().to_vec());
            raw.push(d.distances);
        }
        let title = format!(
            "{}: distances over {} frames (thin: per frame, thick: filtered, beta {})",
            a.model.display(),
            a.images.len(),
            stab.beta()
        );
        vctx::app::plot::distances_png(&a.output, &title, &names, &raw, &filtered, &stable)?;
    } else {
        let labels = a
            .labels
            .as_ref()
            .expect("clap requires --labels without --distances");
        let mut sets = vec![(load_labels(labels, false)?, false)];
        if let Some(t) = &a.test {
            sets.push((load_labels(t, false)?, true));
        }
        let mut feats = Vec::new();
        for (set, hollow) in &sets {
            feats.push((extract_one_each(&mut ex, &set.paths(), "plot")?, *hollow));
        }
        let lda = m.lda()?;
        let mut samples: Vec<(&[f64], usize, bool)> = Vec::new();
        for ((set, _), (f, hollow)) in sets.iter().zip(&feats) {
            for ((_, label), v) in set.items.iter().zip(f) {
                let class = names.iter().position(|n| n == label).unwrap_or(names.len());
                samples.push((&v[..], class, *hollow));
            }
        }
        let title = format!(
            "{}: samples on the first two discriminant axes",
            a.model.display()
        );
        vctx::app::plot::lda_scatter_png(&a.output, &title, lda, &names, &samples)?;
    }
    eprintln!("vctx: wrote {}", a.output.display());
    Ok(())
}
