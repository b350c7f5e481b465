//! The WGSL sources (from `shaders/`) and their entry points.

/// `shaders/pyramid.wgsl`.
pub const PYRAMID: &str = include_str!("../../shaders/pyramid.wgsl");
/// `shaders/autocorr.wgsl`.
pub const AUTOCORR: &str = include_str!("../../shaders/autocorr.wgsl");
/// `shaders/octave.wgsl`.
pub const OCTAVE: &str = include_str!("../../shaders/octave.wgsl");

/// Every shader: (file name, source, compute entry points).
#[cfg(test)]
pub const SHADERS: &[(&str, &str, &[&str])] = &[
    ("pyramid.wgsl", PYRAMID, &["blur", "decimate", "pyr_up"]),
    (
        "autocorr.wgsl",
        AUTOCORR,
        &["tile_sums", "tile_means", "reduce_means"],
    ),
    ("octave.wgsl", OCTAVE, &["octave"]),
];

/// Parses and validates a shader with naga (no GPU needed); the error names the file.
#[cfg(test)]
pub fn validate(name: &str, source: &str) -> Result<naga::Module, String> {
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| format!("{name}: {}", e.emit_to_string(source)))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .map_err(|e| format!("{name}: {}", e.emit_to_string(source)))?;
    Ok(module)
}

/// Replaces the text between `// BEGIN {marker}` and `// END {marker}` (exclusive) with `code`.
fn replace_block(src: &str, marker: &str, code: &str) -> String {
    let begin = format!("// BEGIN {marker}\n");
    let end = format!("// END {marker}\n");
    let i = src.find(&begin).expect("shader block begins") + begin.len();
    let j = src[i..].find(&end).expect("shader block ends") + i;
    // Keep the END line's indentation.
    let j = src[..j].rfind('\n').map_or(j, |k| k + 1);
    format!("{}{}{}", &src[..i], code, &src[j..])
}

/// `autocorr.wgsl` specialised for one mask table (rows of (order, i1, i2, 0) as the plan
/// builds them) and window radius: the window loads and slides and the products of every chunk become
/// straight-line code with constant indices, the form GPUs keep in registers. The generic
/// loops it replaces compute the same sums (the GPU tests run the specialised form).
pub fn autocorr_for(masks: &[[i32; 4]], radius: usize) -> String {
    use std::fmt::Write;
    let r = radius as i32;
    let side = 2 * r + 1;
    // The window's first 2r rows (for the centre one row up), then the slide to the next row.
    let mut window = String::new();
    for dy in -r..r {
        for dx in -r..=r {
            let _ = writeln!(
                window,
                "    (*win)[{}] = band_value(bd, frame, y + ({dy}), x + ({dx}), mean);",
                (dy + r + 1) * side + dx + r
            );
        }
    }
    let mut slide = String::new();
    for i in 0..2 * r * side {
        let _ = writeln!(slide, "    (*win)[{i}] = (*win)[{}];", i + side);
    }
    for dx in -r..=r {
        let _ = writeln!(
            slide,
            "    (*win)[{}] = band_value(bd, frame, y + ({r}), x + ({dx}), mean);",
            2 * r * side + dx + r
        );
    }
    let centre = r * side + r;
    let mut code = String::new();
    let _ = writeln!(code, "    let c = (*win)[{centre}];");
    // Order-1 products c·w_i, shared by the order-2 masks that start with i.
    let mut firsts: Vec<i32> = masks.iter().filter(|m| m[0] >= 1).map(|m| m[1]).collect();
    firsts.sort_unstable();
    firsts.dedup();
    for i in &firsts {
        let _ = writeln!(code, "    let p{i} = c * (*win)[{i}];");
    }
    let _ = writeln!(code, "    switch chunk {{");
    for (k, chunk) in masks.chunks(super::uniforms::CHUNK as usize).enumerate() {
        let _ = writeln!(code, "        case {k}u: {{");
        for (m, mk) in chunk.iter().enumerate() {
            let term = match mk[0] {
                0 => "c".to_string(),
                1 => format!("p{}", mk[1]),
                _ => format!("p{} * (*win)[{}]", mk[1], mk[2]),
            };
            let _ = writeln!(code, "            (*acc)[{m}] += {term};");
        }
        let _ = writeln!(code, "        }}");
    }
    let _ = writeln!(code, "        default: {{}}");
    let _ = writeln!(code, "    }}");
    let src = replace_block(AUTOCORR, "GENERIC WINDOW", &window);
    let src = replace_block(&src, "GENERIC SLIDE", &slide);
    replace_block(&src, "GENERIC MASKS", &code)
}
