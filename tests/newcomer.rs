//! What a new user meets first (issue: a newcomer's first hour): every papercut found then,
//! through the built binary, each with a test that failed before its fix.

mod common;
use common::{tempdir, texture, vctx, vctx_status};
use serde_json::Value;
use std::io::Write;

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

#[test]
fn serve_refuses_a_missing_model_unless_create_is_given() {
    let d = tempdir("newcomer-serve");
    let missing = d.join("misspelled.vctx");
    let m = missing.to_str().unwrap();
    let (code, _, err) = vctx_status(&["serve", "--model", m]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("misspelled.vctx") && err.contains("--create"),
        "{err}"
    );
    assert!(!missing.exists());
    // With --create it starts, says so, and saves what it was taught at the end of input.
    let mut child = common::spawn_serve(&["--model", m, "--create", "--allow-any-path"]);
    let mut stdin = child.stdin.take().unwrap();
    for (i, label) in ["brick", "grass"].iter().enumerate() {
        for n in 0..3 {
            let req = serde_json::json!({"id": i * 3 + n, "mode": "train_new", "class": label, "image": texture("train", label, n)});
            let req = match n {
                0 => req,
                _ => {
                    serde_json::json!({"id": i * 3 + n, "mode": "train", "class": label, "image": texture("train", label, n)})
                }
            };
            writeln!(stdin, "{req}").unwrap();
        }
    }
    drop(stdin);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("starting a new, empty model"), "{err}");
    let answers: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(answers.iter().all(|a| a["ok"] == true), "{answers:?}");
    assert_eq!(vctx::Model::load(&missing).unwrap().stats().total(), 6);
}

#[test]
fn bench_and_verify_gpu_sizes_are_checked_before_anything_is_allocated() {
    // 10^10 pixels: the pixel limit (exit 1 with the limit's name, not an abort).
    let (code, _, err) = vctx_status(&[
        "bench", "--width", "100000", "--height", "100000", "--frames", "1",
    ]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("max-pixels") && err.contains("16777216"),
        "{err}"
    );
    let (code, _, err) = vctx_status(&["verify-gpu", "--size", "99999x99999"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("99999x99999"), "{err}");
    // Too small a frame names the configuration's smallest one.
    let (code, _, err) = vctx_status(&["bench", "--width", "0", "--frames", "1"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("at least 9x9"), "{err}");
    // The limit is a setting: a lower --max-pixels refuses a default-size frame.
    let (code, _, err) = vctx_status(&["bench", "--frames", "1", "--max-pixels", "1000"]);
    assert!(code == Some(1) && err.contains("307200 pixels"), "{err}");
    // Frames held in memory are bounded too.
    let (code, _, err) = vctx_status(&["bench", "--batch", "100000", "--frames", "1"]);
    assert!(code == Some(1) && err.contains("GiB"), "{err}");
}

#[test]
fn an_absurd_thread_count_is_capped_with_a_warning() {
    let (code, out, err) = vctx_status(&[
        "bench",
        "--threads",
        "100000",
        "--frames",
        "2",
        "--width",
        "64",
        "--height",
        "48",
        "--json",
    ]);
    assert_eq!(code, Some(0), "{err}");
    let j = common::last_json(&out);
    assert_eq!(j["threads"], 4 * cores() as u64, "{j}");
    assert!(err.contains("100000 threads asked for"), "{err}");
}

#[test]
fn walks_refuses_zero_seeds() {
    let (code, out, err) = vctx_status(&["walks", "--seeds", "0"]);
    assert_eq!(code, Some(1), "{out}{err}");
    assert!(err.contains("seeds") && !out.contains("inf"), "{err}");
}

#[test]
fn man_prints_one_page_or_writes_them_all_into_a_folder() {
    let d = tempdir("newcomer-man");
    let run = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_vctx"))
            .args(args)
            .current_dir(&d)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).into_owned(),
        )
    };
    let (code, page) = run(&["man"]);
    assert_eq!(code, Some(0));
    assert!(
        page.starts_with(".ie") || page.contains(".TH vctx 1"),
        "{page}"
    );
    let (code, page) = run(&["man", "classify"]);
    assert_eq!(code, Some(0));
    assert!(page.contains("vctx\\-classify"), "{page}");
    assert!(
        std::fs::read_dir(&d).unwrap().next().is_none(),
        "nothing written into the current folder"
    );
    let (code, _) = run(&["man", "nosuch"]);
    assert_eq!(code, Some(1));
    let (code, _) = run(&["man", "-o", "pages"]);
    assert_eq!(code, Some(0));
    let pages = std::fs::read_dir(d.join("pages")).unwrap().count();
    assert!(pages >= 18, "{pages}");
}

#[test]
fn train_says_when_it_continues_a_model_and_new_starts_over() {
    let d = tempdir("newcomer-train");
    let model = d.join("m.vctx");
    let m = model.to_str().unwrap();
    let labels = common::data("textures/train").display().to_string();
    let (ok, _, err) = vctx(&["train", "--labels", &labels, "--model", m]);
    assert!(ok && !err.contains("continuing"), "{err}");
    let (ok, _, err) = vctx(&["train", "--labels", &labels, "--model", m]);
    assert!(ok, "{err}");
    assert!(
        // Three samples per image under the default's two band shifts.
        err.contains("continuing") && err.contains("54 samples already, adding 18 images"),
        "{err}"
    );
    assert_eq!(vctx::Model::load(&model).unwrap().stats().total(), 108);
    let (ok, _, err) = vctx(&["train", "--labels", &labels, "--model", m, "--new"]);
    assert!(ok && !err.contains("continuing"), "{err}");
    assert_eq!(vctx::Model::load(&model).unwrap().stats().total(), 54);
}

#[test]
fn eval_heads_the_confusion_matrix_columns_with_the_class_names() {
    let tr = common::data("textures/train").display().to_string();
    let te = common::data("textures/test").display().to_string();
    let (ok, out, err) = vctx(&["eval", "--train", &tr, "--test", &te]);
    assert!(ok, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    let head = lines.iter().position(|l| l.contains("rate")).unwrap();
    let cols: Vec<&str> = lines[head].split_whitespace().collect();
    assert_eq!(cols, ["class", "rate", "brick", "grass", "gravel"], "{out}");
    // Each row: the class, its rate and one count per predicted class.
    for row in &lines[head + 1..head + 4] {
        assert_eq!(row.split_whitespace().count(), 5, "{row}");
    }
}

#[test]
fn a_mistyped_model_option_is_not_taken_for_another_option() {
    let (code, _, err) = vctx_status(&["classify", "--modle", "m.vctx", "x.png"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("'--model'"), "{err}");
    assert!(
        !err.contains("--mode ") && !err.contains("'--mode'"),
        "{err}"
    );
}

/// The figures' legends sit beside the chart (never over data) and name every mark.
#[test]
fn plot_legends_are_beside_the_data() {
    let d = tempdir("newcomer-plot");
    let model = d.join("m.vctx");
    common::train_textures(&model);
    let png = d.join("lda.png");
    let tr = common::data("textures/train").display().to_string();
    let (ok, _, err) = vctx(&[
        "plot",
        "--model",
        model.to_str().unwrap(),
        "--labels",
        &tr,
        "--output",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let img = image::open(&png).unwrap().to_rgb8();
    // The chart is the left 900 columns; the legend panel right of it has marks, and the
    // chart's top-right corner (where plotters puts a legend) holds no legend box border.
    let ink = |x0: u32, x1: u32, y0: u32, y1: u32| {
        (x0..x1)
            .flat_map(|x| (y0..y1).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 != [255, 255, 255])
            .count()
    };
    assert!(
        ink(900, img.width(), 0, 200) > 100,
        "the legend panel is empty"
    );
    let black_rows = (20..220)
        .filter(|&y| {
            (650..880)
                .filter(|&x| img.get_pixel(x, y).0 == [0, 0, 0])
                .count()
                > 150
        })
        .count();
    assert_eq!(black_rows, 0, "a legend box is drawn over the chart");
    // The distances figure has the legend panel too.
    let dist = d.join("d.png");
    let frames: Vec<String> = (0..3).map(|n| texture("test", "brick", n)).collect();
    let mut args = vec![
        "plot",
        "--model",
        model.to_str().unwrap(),
        "--distances",
        "--output",
        dist.to_str().unwrap(),
    ];
    args.extend(frames.iter().map(String::as_str));
    let (ok, _, err) = vctx(&args);
    assert!(ok, "{err}");
    assert_eq!(image::open(&dist).unwrap().width(), 1210);
}
