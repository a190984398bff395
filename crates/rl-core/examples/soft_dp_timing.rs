//! Times soft backward induction plus the forward occupancy pass on an MDP read from JSON, for
//! the side-by-side comparison with `imitation` (`scripts/compare_mce.py`).
//!
//! ```text
//! cargo run --release -p rl-core --example soft_dp_timing -- mdp.json --repeats 50
//! ```
//!
//! The JSON holds `transition` (`T[s][a][s′]`, nested or flat), `reward` (`r(s)`, `S` numbers),
//! `init`, `horizon` and optionally `gamma` (default 1). The program prints one JSON object:
//! the median milliseconds of the prepared path (the [`Dynamics`] built once, as MaxEnt IRL
//! does) and of the one-shot `&FiniteMdp` path (which also prepares the dynamics), the
//! representation chosen, `V_0`, the occupancy total (`H + 1`) and `Dcum = Σ_{t≤H} γᵗ d_t`.

use std::time::Instant;

use rl_core::{
    Dynamics, FiniteMdp, Representation, Reward, RlError, discounted_visitation,
    soft_backward_induction, soft_backward_induction_with, state_occupancy, state_occupancy_with,
};
use serde_json::{Value, json};

fn floats(v: &Value, out: &mut Vec<f64>) -> Result<(), String> {
    match v {
        Value::Array(items) => items.iter().try_for_each(|x| floats(x, out)),
        Value::Number(x) => {
            out.push(x.as_f64().ok_or("a number that is not an f64")?);
            Ok(())
        }
        other => Err(format!("expected numbers, found {other}")),
    }
}

fn field(doc: &Value, name: &str) -> Result<Vec<f64>, String> {
    let mut out = Vec::new();
    floats(
        doc.get(name)
            .ok_or_else(|| format!("missing field `{name}`"))?,
        &mut out,
    )?;
    Ok(out)
}

fn median_ms(mut samples: Vec<f64>) -> f64 {
    samples.sort_by(f64::total_cmp);
    let n = samples.len();
    if n % 2 == 1 {
        samples[n / 2]
    } else {
        0.5 * (samples[n / 2 - 1] + samples[n / 2])
    }
}

fn run() -> Result<Value, String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .ok_or("usage: soft_dp_timing <mdp.json> [--repeats N]")?;
    let repeats = match args.iter().position(|a| a == "--repeats") {
        Some(k) => args
            .get(k + 1)
            .and_then(|x| x.parse::<usize>().ok())
            .filter(|&n| n > 0)
            .ok_or("--repeats needs a positive integer")?,
        None => 20,
    };
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
    let doc: Value = serde_json::from_str(&text).map_err(|e| format!("{path}: {e}"))?;
    let reward = field(&doc, "reward")?;
    let init = field(&doc, "init")?;
    let transition = field(&doc, "transition")?;
    let n_states = reward.len();
    let n_actions = transition.len() / (n_states * n_states).max(1);
    let horizon = doc["horizon"]
        .as_u64()
        .ok_or("missing integer field `horizon`")? as usize;
    let gamma = doc.get("gamma").and_then(Value::as_f64).unwrap_or(1.0);
    let mdp = FiniteMdp::from_dense(
        n_states,
        n_actions,
        &transition,
        Reward::State(reward),
        gamma,
        horizon,
        init,
    )
    .map_err(|e: RlError| e.to_string())?;

    let dynamics = Dynamics::new(&mdp);
    let table = mdp.reward_table();
    let solve_prepared = || -> Result<_, RlError> {
        let sol = soft_backward_induction_with(&dynamics, &table, 1.0)?;
        let d = state_occupancy_with(&dynamics, &sol)?;
        Ok((sol, d))
    };
    let solve_oneshot = || -> Result<_, RlError> {
        let sol = soft_backward_induction(&mdp, 1.0)?;
        let d = state_occupancy(&mdp, &sol)?;
        Ok((sol, d))
    };
    // One untimed run of each warms caches and the allocator.
    let (sol, d) = solve_prepared().map_err(|e| e.to_string())?;
    solve_oneshot().map_err(|e| e.to_string())?;
    let mut prepared = Vec::with_capacity(repeats);
    let mut oneshot = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let start = Instant::now();
        std::hint::black_box(solve_prepared().map_err(|e| e.to_string())?);
        prepared.push(start.elapsed().as_secs_f64() * 1e3);
        let start = Instant::now();
        std::hint::black_box(solve_oneshot().map_err(|e| e.to_string())?);
        oneshot.push(start.elapsed().as_secs_f64() * 1e3);
    }
    let dcum = discounted_visitation(&d, n_states, gamma).map_err(|e| e.to_string())?;
    Ok(json!({
        "n_states": n_states,
        "n_actions": n_actions,
        "horizon": horizon,
        "nnz": mdp.nnz(),
        "representation": match dynamics.representation() {
            Representation::Dense => "dense",
            Representation::Sparse => "sparse",
        },
        "repeats": repeats,
        "prepared_ms": median_ms(prepared),
        "oneshot_ms": median_ms(oneshot),
        "v0": sol.v(0),
        "occupancy_sum": d.iter().sum::<f64>(),
        "dcum": dcum,
    }))
}

fn main() {
    match run() {
        Ok(v) => println!("{v}"),
        Err(e) => {
            eprintln!("soft_dp_timing: {e}");
            std::process::exit(2);
        }
    }
}
