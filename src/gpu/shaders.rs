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

/// Where the text between `// BEGIN {marker}` and `// END {marker}` lies (exclusive; up to
/// the END line's indentation).
fn block_range(src: &str, marker: &str) -> (usize, usize) {
    let begin = format!("// BEGIN {marker}\n");
    let end = format!("// END {marker}\n");
    let i = src.find(&begin).expect("shader block begins") + begin.len();
    let j = src[i..].find(&end).expect("shader block ends") + i;
    // Keep the END line's indentation.
    (i, src[..j].rfind('\n').map_or(j, |k| k + 1))
}

/// Replaces the text between `// BEGIN {marker}` and `// END {marker}` (exclusive) with `code`.
fn replace_block(src: &str, marker: &str, code: &str) -> String {
    let (i, j) = block_range(src, marker);
    format!("{}{}{}", &src[..i], code, &src[j..])
}

/// The text between `// BEGIN {marker}` and `// END {marker}`.
fn block(src: &str, marker: &str) -> String {
    let (i, j) = block_range(src, marker);
    src[i..j].to_string()
}

/// The mask table's chunks of CHUNK masks, with their indices.
fn chunks_of(masks: &[[i32; 4]]) -> Vec<(usize, &[[i32; 4]])> {
    masks
        .chunks(super::uniforms::CHUNK as usize)
        .enumerate()
        .collect()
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
    let r = radius as i32;
    let chunks = chunks_of(masks);
    let read = |y: String, x: String| format!("band_value(bd, frame, {y}, {x}, mean)");
    let window = window_code(r, rows, &read);
    let walk = walk_code(&chunks, r, rows, &read);
    let src = specialise(&window, &walk, r, rows);
    match subgroups {
        false => src,
        true => {
            let src = replace_block(&src, "SUBGROUP BUILTINS", SUBGROUP_BUILTINS);
            replace_block(&src, "REDUCE", SUBGROUP_REDUCE)
        }
    }
}

/// [`autocorr_for`] with every mask chunk summed by one workgroup (one pipeline, one dispatch):
/// the workgroup first copies its tile of the band, with the window's margins, in workgroup
/// memory — the band's values are loaded from the planes once for all chunks (5x5: six) —
/// then walks it once per chunk, each chunk's walk its own straight-line function.
pub fn autocorr_shared_tile(
    masks: &[[i32; 4]],
    radius: usize,
    rows: i32,
    subgroups: bool,
) -> String {
    use std::fmt::Write;
    let r = radius as i32;
    let wg = super::uniforms::WG as i32;
    let (sw, sh) = shared_tile_size(radius, rows);
    let read = |y: String, x: String| format!("tile_value({y}, {x})");
    let window = window_code(r, rows, &read);
    let src = specialise(&window, "", r, rows);
    let mut extra = format!(
        "
// The band tile `tile_sums` copies into workgroup memory: band rows from tile_y0, columns
// from tile_x0, {sw} a row.
var<workgroup> tile_cache: array<f32, {}>;
var<private> tile_y0: i32;
var<private> tile_x0: i32;

fn tile_value(y: i32, x: i32) -> f32 {{
    return tile_cache[(y - tile_y0) * {sw} + (x - tile_x0)];
}}
",
        sw * sh
    );
    let chunks = chunks_of(masks);
    for &(k, chunk) in &chunks {
        let body = walk_code(&[(k, chunk)], r, rows, &read);
        let _ = write!(
            extra,
            "
fn walk_{k}(win: ptr<function, array<f32, {}>>, acc: ptr<function, array<f32, CHUNK>>, y: i32, x: i32, n: i32) {{
    let chunk = {k}u;
{body}}}
",
            window_len(r, rows)
        );
    }
    let reduce = match subgroups {
        false => block(&src, "REDUCE"),
        true => SUBGROUP_REDUCE.to_string(),
    };
    let mut body = format!(
        "    let tile = tiles[wid.x];
    let frame = wid.y;
    let bd = bands[tile.band];
    var mean = 0.0;
    if p.use_mean != 0u {{
        mean = means[frame * p.num_bands + tile.band];
    }}
    let x = i32(bd.x0 + tile.x + lid);
    let y = i32(bd.y0 + tile.y);
    tile_y0 = y - {r};
    tile_x0 = i32(bd.x0 + tile.x) - {r};
    // The tile's rows, the window's margins and the last step's overshoot (masked in the walk).
    let count = {sw}u * (tile.n + {}u);
    for (var i = lid; i < count; i += {wg}u) {{
        let by = tile_y0 + i32(i / {sw}u);
        let bx = tile_x0 + i32(i % {sw}u);
        var v = 0.0;
        if by >= 0 && bx >= 0 && by < i32(bd.h) && bx < i32(bd.w) {{
            v = band_value(bd, frame, by, bx, mean);
        }}
        tile_cache[i] = v;
    }}
    workgroupBarrier();
    let in_region = tile.x + lid < bd.rw;
",
        2 * r + rows - 1
    );
    for &(k, _) in &chunks {
        let _ = write!(
            body,
            "    {{
        let m0 = {k}u * CHUNK;
        let mcount = min(CHUNK, p.masks - m0);
        var acc: array<f32, CHUNK>;
        if in_region {{
            var win: array<f32, {}>;
            load_window(&win, bd, frame, y, x, mean, {r});
            walk_{k}(&win, &acc, y, x, i32(tile.n));
        }}
{reduce}        // The next chunk reuses the workgroup's sums.
        workgroupBarrier();
    }}
",
            window_len(r, rows)
        );
    }
    let src = replace_block(&src, "TILE SUMS", &body);
    let src = match subgroups {
        false => src,
        true => replace_block(&src, "SUBGROUP BUILTINS", SUBGROUP_BUILTINS),
    };
    src + &extra
}

/// The workgroup-memory tile of [`autocorr_shared_tile`]: (columns, rows) of f32.
pub fn shared_tile_size(radius: usize, rows: i32) -> (i32, i32) {
    let r = radius as i32;
    let wg = super::uniforms::WG as i32;
    (wg + 2 * r, super::plan::TILE_ROWS as i32 + 2 * r + rows - 1)
}

/// The window's length: `rows` new rows and the 2r above them, of 2r + 1 values (at least the
/// generic kernel's 25).
fn window_len(r: i32, rows: i32) -> i32 {
    ((2 * r + rows) * (2 * r + 1)).max(25)
}

/// The first window rows' loads (`read` gives a band value's expression for (row, column)):
/// before the first step rows `rows` .. `rows` + 2r − 1 hold band rows y − r .. y + r − 1.
fn window_code(r: i32, rows: i32, read: &dyn Fn(String, String) -> String) -> String {
    use std::fmt::Write;
    let side = 2 * r + 1;
    let mut window = String::new();
    for j in 0..2 * r {
        for dx in -r..=r {
            let _ = writeln!(
                window,
                "    (*win)[{}] = {};",
                (rows + j) * side + dx + r,
                read(format!("y + ({})", j - r), format!("x + ({dx})"))
            );
        }
    }
    window
}

/// The walk's straight-line loop over `chunks` (index, masks) of the mask table: after a
/// step's slide, window row j is band row y + k − r + j (j < 2r + rows): the points of the
/// step are the centres y + k + q, q < rows, on window rows q ..= q + 2r.
fn walk_code(
    chunks: &[(usize, &[[i32; 4]])],
    r: i32,
    rows: i32,
    read: &dyn Fn(String, String) -> String,
) -> String {
    use std::fmt::Write;
    let side = 2 * r + 1;
    let mut walk = String::new();
    let _ = writeln!(walk, "    for (var k = 0; k < n; k += {rows}) {{");
    for i in 0..2 * r * side {
        let _ = writeln!(walk, "        (*win)[{i}] = (*win)[{}];", i + rows * side);
    }
    for j in 2 * r..2 * r + rows {
        for dx in -r..=r {
            let _ = writeln!(
                walk,
                "        (*win)[{}] = {};",
                j * side + dx + r,
                read(format!("y + k + ({})", j - r), format!("x + ({dx})"))
            );
        }
    }
    // Order-1 products c·w_i per point, shared by the order-2 masks that start with i.
    let used: Vec<&[i32; 4]> = chunks.iter().flat_map(|(_, c)| c.iter()).collect();
    let mut firsts: Vec<i32> = used.iter().filter(|m| m[0] >= 1).map(|m| m[1]).collect();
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
    let sums = |walk: &mut String, chunk: &[[i32; 4]], indent: &str| {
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
            let _ = writeln!(walk, "{indent}(*acc)[{m}] += {sum};");
        }
    };
    // The pipeline's chunk is a constant (CHUNK_ID, or walk_k's own): the switch folds.
    let _ = writeln!(walk, "        switch chunk {{");
    for (k, chunk) in chunks {
        let _ = writeln!(walk, "            case {k}u: {{");
        sums(&mut walk, chunk, "                ");
        let _ = writeln!(walk, "            }}");
    }
    let _ = writeln!(walk, "            default: {{}}");
    let _ = writeln!(walk, "        }}");
    let _ = writeln!(walk, "    }}");
    walk
}

/// `autocorr.wgsl` with the window loads and the walk replaced (the generic one-point slide
/// and products dropped: no table reads left), its window sized for `rows` per step.
fn specialise(window: &str, walk: &str, r: i32, rows: i32) -> String {
    let src = AUTOCORR.replace(
        "array<f32, 36>",
        &format!("array<f32, {}>", window_len(r, rows)),
    );
    let src = replace_block(&src, "GENERIC WINDOW", window);
    let src = replace_block(&src, "GENERIC SLIDE", "");
    let src = replace_block(&src, "GENERIC MASKS", "");
    replace_block(&src, "GENERIC WALK", walk)
}

/// `tile_sums`'s subgroup builtins (naga 31 takes subgroup operations without `enable`).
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
