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
    validate_with(name, source, naga::valid::Capabilities::empty())
}

/// [`validate`] for a device with `caps` (e.g. subgroup operations).
#[cfg(test)]
pub fn validate_with(
    name: &str,
    source: &str,
    caps: naga::valid::Capabilities,
) -> Result<naga::Module, String> {
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| format!("{name}: {}", e.emit_to_string(source)))?;
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps)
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
/// builds them) and window radius: the walk down a column becomes straight-line code with
/// constant indices, the form GPUs keep in registers — per step `rows` new window rows
/// loaded, the rows above moved up, and every mask's products of the step's points added to
/// its sum. The generic loops it replaces compute the same sums (one point per step, the
/// table read from a buffer; the GPU tests run both).
/// `rows` reference points per step ([`super::Tuning::sums_rows`]): their products are added
/// to each sum at once. With `subgroups` (the device has subgroup operations) the workgroup's
/// sums per mask are added by `subgroupAdd` within each subgroup, then across the subgroups in
/// subgroup order: deterministic on a device, in another order than the pairwise form.
pub fn autocorr_for(masks: &[[i32; 4]], radius: usize, rows: i32, subgroups: bool) -> String {
    use std::fmt::Write;
    let r = radius as i32;
    let side = 2 * r + 1;
    // After a step's slide, window row j is band row y + k − r + j (j < 2r + rows): the points
    // of the step are the centres y + k + q, q < rows, on window rows q ..= q + 2r.
    // Before the first step: rows `rows` .. `rows` + 2r − 1 hold band rows y − r .. y + r − 1.
    let mut window = String::new();
    for j in 0..2 * r {
        for dx in -r..=r {
            let _ = writeln!(
                window,
                "    (*win)[{}] = band_value(bd, frame, y + ({}), x + ({dx}), mean);",
                (rows + j) * side + dx + r,
                j - r
            );
        }
    }
    let mut walk = String::new();
    let _ = writeln!(walk, "    for (var k = 0; k < n; k += {rows}) {{");
    for i in 0..2 * r * side {
        let _ = writeln!(walk, "        (*win)[{i}] = (*win)[{}];", i + rows * side);
    }
    for j in 2 * r..2 * r + rows {
        for dx in -r..=r {
            let _ = writeln!(
                walk,
                "        (*win)[{}] = band_value(bd, frame, y + k + ({}), x + ({dx}), mean);",
                j * side + dx + r,
                j - r
            );
        }
    }
    // Order-1 products c·w_i per point, shared by the order-2 masks that start with i.
    let mut firsts: Vec<i32> = masks.iter().filter(|m| m[0] >= 1).map(|m| m[1]).collect();
    firsts.sort_unstable();
    firsts.dedup();
    let centre = r * side + r;
    for q in 0..rows {
        // A point past the tile's rows adds nothing (select, not a product: its window may
        // hold anything).
        let _ = writeln!(walk, "        let in{q} = k + {q} < n;");
        let _ = writeln!(walk, "        let c{q} = (*win)[{}];", centre + q * side);
        for i in &firsts {
            let _ = writeln!(
                walk,
                "        let p{i}_{q} = c{q} * (*win)[{}];",
                i + q * side
            );
        }
    }
    let _ = writeln!(walk, "        switch chunk {{");
    for (k, chunk) in masks.chunks(super::uniforms::CHUNK as usize).enumerate() {
        let _ = writeln!(walk, "            case {k}u: {{");
        for (m, mk) in chunk.iter().enumerate() {
            let term = |q: i32| match mk[0] {
                0 => format!("c{q}"),
                1 => format!("p{}_{q}", mk[1]),
                _ => format!("p{}_{q} * (*win)[{}]", mk[1], mk[2] + q * side),
            };
            let sum = (0..rows)
                .map(|q| match q {
                    0 => term(0),
                    _ => format!("select(0.0, {}, in{q})", term(q)),
                })
                .collect::<Vec<_>>()
                .join(" + ");
            let _ = writeln!(walk, "                (*acc)[{m}] += {sum};");
        }
        let _ = writeln!(walk, "            }}");
    }
    let _ = writeln!(walk, "            default: {{}}");
    let _ = writeln!(walk, "        }}");
    let _ = writeln!(walk, "    }}");
    // The generic one-point slide and products are not used: no table reads left.
    let win = ((2 * r + rows) * side).max(25);
    let src = AUTOCORR.replace("array<f32, 36>", &format!("array<f32, {win}>"));
    let src = replace_block(&src, "GENERIC WINDOW", &window);
    let src = replace_block(&src, "GENERIC SLIDE", "");
    let src = replace_block(&src, "GENERIC MASKS", "");
    let src = replace_block(&src, "GENERIC WALK", &walk);
    match subgroups {
        false => src,
        true => {
            let src = replace_block(&src, "SUBGROUP BUILTINS", SUBGROUP_BUILTINS);
            replace_block(&src, "REDUCE", SUBGROUP_REDUCE)
        }
    }
}

/// `tile_sums`'s subgroup builtins (naga 30 takes subgroup operations without `enable`).
const SUBGROUP_BUILTINS: &str = "    @builtin(subgroup_id) sg_id: u32,
    @builtin(subgroup_invocation_id) sg_lane: u32,
    @builtin(num_subgroups) sg_count: u32,
";

/// Each subgroup's sum per mask by `subgroupAdd` (in uniform control flow: every invocation
/// runs it), written by the subgroup's first invocation; invocation m adds mask m's subgroup
/// sums in subgroup order.
const SUBGROUP_REDUCE: &str = "    for (var m = 0u; m < CHUNK; m++) {
        let s = subgroupAdd(acc[m]);
        if sg_lane == 0u {
            shared_sums[sg_id * SUMS_STRIDE + m] = s;
        }
    }
    workgroupBarrier();
    if lid < mcount {
        var total = 0.0;
        for (var g = 0u; g < sg_count; g++) {
            total += shared_sums[g * SUMS_STRIDE + lid];
        }
        partials[(frame * p.num_tiles + wid.x) * p.masks + m0 + lid] = total;
    }
";
