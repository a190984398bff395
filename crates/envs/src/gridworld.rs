//! Gridworlds: tabular MDPs on a grid of cells, with walls, slip, absorbing goal and hazard
//! cells, reward maps, a horizon, and the 4-neighbour state graph over which Markov field
//! policies put their prior (docs/design.md §5, "Gridworlds").
//!
//! The conventions (coordinates, the slip model, the rewards) are documented on [`Gridworld`].
//!
//! # Two families
//! [`GridFamilyParams`] draws seeded gridworlds of two kinds: [`GridFamily::Smooth`], whose
//! optimal policy is uniform over large regions of the grid, and [`GridFamily::Rough`], whose
//! best action changes from cell to cell. [`smoothness`] (and [`Gridworld::smoothness`])
//! measures the difference: the fraction of graph edges whose two states share an action.

use std::fmt;
use std::sync::Arc;

use mrf_graph::{Graph, Potts, StateActionKernel};
use rand::{Rng, RngExt};
use rl_core::{
    DeterministicPolicy, FiniteMdp, MdpEnv, NonStationaryPolicy, Reward, RlError, TabularPolicy,
    TimeLimit,
};

use crate::error::EnvError;

/// Number of actions of a gridworld (the four moves).
pub const NUM_MOVES: usize = 4;

/// A move on the grid; its index is the MDP's action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Move {
    /// Up, `y − 1` (action 0).
    North = 0,
    /// Right, `x + 1` (action 1).
    East = 1,
    /// Down, `y + 1` (action 2).
    South = 2,
    /// Left, `x − 1` (action 3).
    West = 3,
}

impl Move {
    /// The four moves in action order.
    pub const ALL: [Move; NUM_MOVES] = [Move::North, Move::East, Move::South, Move::West];

    /// The action index (0–3).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The move of action `a`, `None` for `a ≥ 4`.
    pub fn from_index(a: usize) -> Option<Move> {
        Move::ALL.get(a).copied()
    }

    /// `(dx, dy)` of the move (`y` grows downwards).
    pub fn delta(self) -> (isize, isize) {
        match self {
            Move::North => (0, -1),
            Move::East => (1, 0),
            Move::South => (0, 1),
            Move::West => (-1, 0),
        }
    }

    /// The arrow that renders the move: `↑ → ↓ ←`.
    pub fn arrow(self) -> char {
        match self {
            Move::North => '↑',
            Move::East => '→',
            Move::South => '↓',
            Move::West => '←',
        }
    }

    /// The move an arrow stands for: `↑ → ↓ ←`, or their ASCII stand-ins `^ > v <`.
    pub fn from_arrow(c: char) -> Option<Move> {
        match c {
            '↑' | '^' => Some(Move::North),
            '→' | '>' => Some(Move::East),
            '↓' | 'v' => Some(Move::South),
            '←' | '<' => Some(Move::West),
            _ => None,
        }
    }
}

/// What a cell of the grid is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CellKind {
    /// A wall: not a state, cannot be entered.
    Wall,
    /// An ordinary free cell.
    Free,
    /// An absorbing goal cell.
    Goal,
    /// An absorbing hazard cell.
    Hazard,
}

impl CellKind {
    /// Goals and hazards absorb.
    pub fn is_absorbing(self) -> bool {
        matches!(self, CellKind::Goal | CellKind::Hazard)
    }

    /// The character of the cell in renderings: `#` wall, `.` free, `G` goal, `X` hazard.
    pub fn symbol(self) -> char {
        match self {
            CellKind::Wall => '#',
            CellKind::Free => '.',
            CellKind::Goal => 'G',
            CellKind::Hazard => 'X',
        }
    }
}

/// Where episodes start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// Always in the cell `(x, y)`, which must be free and not absorbing.
    Cell(usize, usize),
    /// Uniformly over the free cells that are not absorbing (an episode started in a goal or a
    /// hazard would end before its first decision).
    Uniform,
}

/// The parameters of a [`Gridworld`], checked by [`GridworldParams::check`].
///
/// Defaults of [`GridworldParams::new`]: no walls, goals or hazards, `slip = 0`, step reward 0,
/// no reward map, `H = width + height`, `γ = 1`, [`Start::Uniform`].
#[derive(Debug, Clone, PartialEq)]
pub struct GridworldParams {
    width: usize,
    height: usize,
    walls: Vec<(usize, usize)>,
    goals: Vec<((usize, usize), f64)>,
    hazards: Vec<((usize, usize), f64)>,
    slip: f64,
    step_reward: f64,
    cell_rewards: Option<Vec<f64>>,
    horizon: usize,
    gamma: f64,
    start: Start,
}

/// Gridworld parameters that passed [`GridworldParams::check`]; [`ValidGridworldParams::build`]
/// makes the [`Gridworld`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidGridworldParams {
    params: GridworldParams,
    /// The kind of every cell, row-major.
    kinds: Vec<CellKind>,
    /// `R(c)` of every cell, row-major (0 on walls).
    entry: Vec<f64>,
}

impl GridworldParams {
    /// A `width × height` grid of free cells; see the type's docs for the defaults.
    pub fn new(width: usize, height: usize) -> Self {
        GridworldParams {
            width,
            height,
            walls: Vec::new(),
            goals: Vec::new(),
            hazards: Vec::new(),
            slip: 0.0,
            step_reward: 0.0,
            cell_rewards: None,
            horizon: width.saturating_add(height),
            gamma: 1.0,
            start: Start::Uniform,
        }
    }

    /// Makes `(x, y)` a wall.
    pub fn wall(mut self, x: usize, y: usize) -> Self {
        self.walls.push((x, y));
        self
    }

    /// Makes every cell of `cells` a wall.
    pub fn walls(mut self, cells: impl IntoIterator<Item = (usize, usize)>) -> Self {
        self.walls.extend(cells);
        self
    }

    /// Makes `(x, y)` an absorbing goal whose entry pays `reward` (on top of the reward map).
    pub fn goal(mut self, x: usize, y: usize, reward: f64) -> Self {
        self.goals.push(((x, y), reward));
        self
    }

    /// Makes `(x, y)` an absorbing hazard whose entry pays `reward` (usually negative; on top of
    /// the reward map).
    pub fn hazard(mut self, x: usize, y: usize, reward: f64) -> Self {
        self.hazards.push(((x, y), reward));
        self
    }

    /// The slip probability, in `[0, 1]`: with probability `slip` the move goes in one of the
    /// three other directions, uniformly.
    pub fn slip(mut self, slip: f64) -> Self {
        self.slip = slip;
        self
    }

    /// The reward of every action taken in a non-absorbing state (e.g. a negative cost of time).
    pub fn step_reward(mut self, reward: f64) -> Self {
        self.step_reward = reward;
        self
    }

    /// The reward map: the entry reward of every cell, row-major (`width · height` entries;
    /// entries on walls must be finite and are never paid).
    pub fn cell_rewards(mut self, rewards: Vec<f64>) -> Self {
        self.cell_rewards = Some(rewards);
        self
    }

    /// The horizon `H ≥ 1` (decisions per episode).
    pub fn horizon(mut self, horizon: usize) -> Self {
        self.horizon = horizon;
        self
    }

    /// The discount factor `γ ∈ [0, 1]`.
    pub fn gamma(mut self, gamma: f64) -> Self {
        self.gamma = gamma;
        self
    }

    /// The start distribution.
    pub fn start(mut self, start: Start) -> Self {
        self.start = start;
        self
    }

    /// Validates the parameters. Errors ([`EnvError::InvalidParameter`], naming the parameter
    /// and the cell): an empty grid or one with more than `u32::MAX` cells; a wall, goal or
    /// hazard outside the grid, or a cell given two roles (or the same role twice); no free
    /// cell; `slip ∉ [0, 1]`; a non-finite reward; a reward map of the wrong length; `H = 0`;
    /// `γ ∉ [0, 1]`; a start cell outside the grid, on a wall or absorbing; a uniform start with
    /// no non-absorbing free cell.
    pub fn check(self) -> Result<ValidGridworldParams, EnvError> {
        let (w, h) = (self.width, self.height);
        if w == 0 || h == 0 {
            return Err(EnvError::param(
                "width × height",
                format!("{w} × {h}"),
                "a grid needs at least one column and one row",
            ));
        }
        let cells = w
            .checked_mul(h)
            .filter(|&c| c <= u32::MAX as usize)
            .ok_or_else(|| {
                EnvError::param(
                    "width × height",
                    format!("{w} × {h}"),
                    "more than u32::MAX cells",
                )
            })?;
        let in_grid = |name: &'static str, (x, y): (usize, usize)| {
            if x < w && y < h {
                Ok(y * w + x)
            } else {
                Err(EnvError::param(
                    name,
                    format!("({x}, {y})"),
                    format!("outside the {w} × {h} grid"),
                ))
            }
        };
        let mut kinds: Vec<Option<CellKind>> = vec![None; cells];
        let mut entry = vec![0.0; cells];
        let mut assign = |name: &'static str, cell: (usize, usize), kind: CellKind| {
            let c = in_grid(name, cell)?;
            if let Some(before) = kinds[c] {
                return Err(EnvError::param(
                    name,
                    format!("({}, {})", cell.0, cell.1),
                    format!("the cell is already a {before:?} cell"),
                ));
            }
            kinds[c] = Some(kind);
            Ok(c)
        };
        for &cell in &self.walls {
            assign("walls", cell, CellKind::Wall)?;
        }
        for (name, list, kind) in [
            ("goals", &self.goals, CellKind::Goal),
            ("hazards", &self.hazards, CellKind::Hazard),
        ] {
            for &(cell, reward) in list {
                let c = assign(name, cell, kind)?;
                if !reward.is_finite() {
                    return Err(EnvError::param(
                        name,
                        format!("reward {reward} at ({}, {})", cell.0, cell.1),
                        "rewards must be finite",
                    ));
                }
                entry[c] = reward;
            }
        }
        let kinds: Vec<CellKind> = kinds
            .into_iter()
            .map(|k| k.unwrap_or(CellKind::Free))
            .collect();
        if kinds.iter().all(|&k| k == CellKind::Wall) {
            return Err(EnvError::param(
                "walls",
                format!("{} walls", self.walls.len()),
                "every cell is a wall; a gridworld needs a free cell",
            ));
        }
        if !(0.0..=1.0).contains(&self.slip) {
            return Err(EnvError::param(
                "slip",
                self.slip,
                "a probability lies in [0, 1]",
            ));
        }
        if !self.step_reward.is_finite() {
            return Err(EnvError::param(
                "step_reward",
                self.step_reward,
                "rewards must be finite",
            ));
        }
        if let Some(map) = &self.cell_rewards {
            if map.len() != cells {
                return Err(EnvError::param(
                    "cell_rewards",
                    format!("{} entries", map.len()),
                    format!("the reward map needs width · height = {cells} entries"),
                ));
            }
            for (c, &r) in map.iter().enumerate() {
                if !r.is_finite() {
                    return Err(EnvError::param(
                        "cell_rewards",
                        format!("{r} at ({}, {})", c % w, c / w),
                        "rewards must be finite",
                    ));
                }
                if kinds[c] != CellKind::Wall {
                    entry[c] += r;
                }
            }
        }
        if self.horizon == 0 {
            return Err(EnvError::param("horizon", 0, "must be ≥ 1"));
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(EnvError::param(
                "gamma",
                self.gamma,
                "a discount factor lies in [0, 1]",
            ));
        }
        match self.start {
            Start::Cell(x, y) => {
                let c = in_grid("start", (x, y))?;
                if kinds[c] != CellKind::Free {
                    return Err(EnvError::param(
                        "start",
                        format!("({x}, {y})"),
                        format!(
                            "episodes must start in a free, non-absorbing cell, not a {:?} cell",
                            kinds[c]
                        ),
                    ));
                }
            }
            Start::Uniform => {
                if !kinds.contains(&CellKind::Free) {
                    return Err(EnvError::param(
                        "start",
                        "Uniform",
                        "no free cell that is not a goal or a hazard to start in",
                    ));
                }
            }
        }
        Ok(ValidGridworldParams {
            params: self,
            kinds,
            entry,
        })
    }
}

impl ValidGridworldParams {
    /// The parameters as given.
    pub fn params(&self) -> &GridworldParams {
        &self.params
    }

    /// Builds the gridworld: its MDP (see [`Gridworld`] for the slip model and the rewards),
    /// state maps, terminal mask and state graph.
    pub fn build(&self) -> Result<Gridworld, EnvError> {
        let p = &self.params;
        let (w, h) = (p.width, p.height);
        let cells = w * h;
        let mut cell_state = vec![u32::MAX; cells];
        let mut state_cell = Vec::new();
        for (c, &kind) in self.kinds.iter().enumerate() {
            if kind != CellKind::Wall {
                // `check` bounds the cell count by u32::MAX.
                cell_state[c] = state_cell.len() as u32;
                state_cell.push(c as u32);
            }
        }
        let n = state_cell.len();
        let kinds: Vec<CellKind> = state_cell.iter().map(|&c| self.kinds[c as usize]).collect();
        let terminal: Vec<bool> = kinds.iter().map(|k| k.is_absorbing()).collect();
        let entry: Vec<f64> = state_cell.iter().map(|&c| self.entry[c as usize]).collect();

        // The state reached by `m` from cell `c`, or `None` off the grid or into a wall.
        let neighbour = |c: usize, m: Move| -> Option<usize> {
            let (x, y) = (c % w, c / w);
            let (dx, dy) = m.delta();
            let nx = x.checked_add_signed(dx).filter(|&v| v < w)?;
            let ny = y.checked_add_signed(dy).filter(|&v| v < h)?;
            let s = cell_state[ny * w + nx];
            (s != u32::MAX).then_some(s as usize)
        };

        let mut builder = FiniteMdp::builder(n, NUM_MOVES)
            .gamma(p.gamma)
            .horizon(p.horizon);
        let mut rewards = vec![0.0; n * NUM_MOVES];
        let mut row: Vec<(usize, f64)> = Vec::with_capacity(NUM_MOVES);
        for s in 0..n {
            if terminal[s] {
                for a in 0..NUM_MOVES {
                    builder = builder.transition(s, a, s, 1.0);
                }
                continue;
            }
            let c = state_cell[s] as usize;
            for a in Move::ALL {
                row.clear();
                for m in Move::ALL {
                    let prob = if m == a { 1.0 - p.slip } else { p.slip / 3.0 };
                    if prob == 0.0 {
                        continue;
                    }
                    let dest = neighbour(c, m).unwrap_or(s);
                    match row.iter_mut().find(|(d, _)| *d == dest) {
                        Some((_, q)) => *q += prob,
                        None => row.push((dest, prob)),
                    }
                }
                // r(s, a) = step_reward + Σ_{s′} T(s, a, s′) R(s′).
                rewards[s * NUM_MOVES + a.index()] =
                    p.step_reward + row.iter().map(|&(d, q)| q * entry[d]).sum::<f64>();
                builder = builder.transitions_from(s, a.index(), &row);
            }
        }
        let init = match p.start {
            Start::Cell(x, y) => {
                let mut d = vec![0.0; n];
                d[cell_state[y * w + x] as usize] = 1.0;
                d
            }
            Start::Uniform => {
                let free = terminal.iter().filter(|&&t| !t).count();
                terminal
                    .iter()
                    .map(|&t| if t { 0.0 } else { 1.0 / free as f64 })
                    .collect()
            }
        };
        let mdp = builder
            .reward(Reward::StateAction(rewards))
            .init(init)
            .build()?;

        // Each cell is joined to its east and south neighbours, so every edge is listed once.
        let mut edges = Vec::with_capacity(2 * n);
        for (s, &c) in state_cell.iter().enumerate() {
            for m in [Move::East, Move::South] {
                if let Some(t) = neighbour(c as usize, m) {
                    edges.push((s as u32, t as u32, 1.0));
                }
            }
        }
        let graph = Graph::from_edges(n, &edges)?;

        Ok(Gridworld {
            width: w,
            height: h,
            slip: p.slip,
            mdp: Arc::new(mdp),
            cell_state,
            state_cell,
            kinds,
            terminal,
            entry,
            graph,
        })
    }
}

/// A gridworld: its finite MDP (states = free cells, actions = the four [`Move`]s), the maps
/// between states and cells, the terminal mask, the 4-neighbour state graph, an environment and
/// renderings. Built by [`ValidGridworldParams::build`].
///
/// # Coordinates and states
/// A cell is `(x, y)` with `x ∈ 0..width` the column and `y ∈ 0..height` the row; row 0 is the
/// top one, so [`Move::North`] decreases `y` and [`Move::East`] increases `x`. Cells are indexed
/// row-major (`y · width + x`). The states of the MDP are the free (non-wall) cells, numbered in
/// that row-major order: [`Gridworld::state`] and [`Gridworld::cell`] convert.
///
/// # Dynamics (the slip model)
/// Four actions, [`Move::North`], [`Move::East`], [`Move::South`], [`Move::West`] (indices 0–3).
/// From a non-absorbing state, the chosen move is carried out with probability `1 − slip`, and
/// each of the three other moves with probability `slip / 3`. A move that would leave the grid or
/// enter a wall leaves the agent where it is. Goal and hazard cells are absorbing: every action
/// there stays put with probability 1.
///
/// # Rewards
/// Each free cell `c` has an *entry reward* `R(c)` = the reward map's entry for `c` (0 without a
/// map) plus the goal or hazard reward if `c` is one. Entering `c` pays `R(c)`, and so does
/// staying in `c` after bumping into a wall or the border. The MDP's state–action rewards are the
/// expectation over the slip model, plus the per-step reward:
///
/// ```text
/// r(s, a) = step_reward + Σ_{s′} T(s, a, s′) · R(s′)      for s not absorbing,
/// r(s, a) = 0                                             for s absorbing (goal or hazard).
/// ```
///
/// So an absorbing cell's reward is collected once, on entry, and nothing is earned afterwards.
/// Hazards are absorbing like goals (a fall off a cliff ends the episode); a cell that merely
/// costs something to cross is a negative entry in the reward map instead.
#[derive(Debug, Clone, PartialEq)]
pub struct Gridworld {
    width: usize,
    height: usize,
    slip: f64,
    mdp: Arc<FiniteMdp>,
    /// State of each cell, row-major; `u32::MAX` on walls.
    cell_state: Vec<u32>,
    /// Row-major cell index of each state.
    state_cell: Vec<u32>,
    kinds: Vec<CellKind>,
    terminal: Vec<bool>,
    entry: Vec<f64>,
    graph: Graph,
}

/// The environment of a gridworld: its MDP with the absorbing cells terminal, cut at the
/// horizon (see [`Gridworld::env`]).
pub type GridworldEnv = TimeLimit<MdpEnv<Arc<FiniteMdp>>>;

impl Gridworld {
    /// Number of columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The slip probability.
    pub fn slip(&self) -> f64 {
        self.slip
    }

    /// Number of states (free cells).
    pub fn num_states(&self) -> usize {
        self.state_cell.len()
    }

    /// The finite MDP.
    pub fn mdp(&self) -> &FiniteMdp {
        &self.mdp
    }

    /// The finite MDP, shared.
    pub fn mdp_arc(&self) -> Arc<FiniteMdp> {
        Arc::clone(&self.mdp)
    }

    /// The state of cell `(x, y)`; `None` off the grid or on a wall.
    pub fn state(&self, x: usize, y: usize) -> Option<usize> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let s = self.cell_state[y * self.width + x];
        (s != u32::MAX).then_some(s as usize)
    }

    /// The cell `(x, y)` of state `s`; `None` for `s ≥` [`Gridworld::num_states`].
    pub fn cell(&self, s: usize) -> Option<(usize, usize)> {
        let c = *self.state_cell.get(s)? as usize;
        Some((c % self.width, c / self.width))
    }

    /// What cell `(x, y)` is; `None` off the grid.
    pub fn cell_kind(&self, x: usize, y: usize) -> Option<CellKind> {
        if x >= self.width || y >= self.height {
            return None;
        }
        Some(match self.state(x, y) {
            None => CellKind::Wall,
            Some(s) => self.kinds[s],
        })
    }

    /// The terminal mask: `true` on goal and hazard states.
    pub fn terminal(&self) -> &[bool] {
        &self.terminal
    }

    /// The entry reward `R(s)` of every state (reward map plus goal or hazard reward).
    pub fn entry_rewards(&self) -> &[f64] {
        &self.entry
    }

    /// The 4-neighbour state graph: an edge of weight 1 between the states of every two
    /// horizontally or vertically adjacent free cells (goals and hazards included).
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The Potts state–action kernel on [`Gridworld::graph`]: `K((s, a), (s′, a′)) = 1` iff `s`
    /// and `s′` are equal or adjacent and `a = a′`.
    pub fn kernel(&self) -> StateActionKernel<Potts> {
        StateActionKernel::new(self.graph.clone(), Potts)
    }

    /// The environment: [`MdpEnv`] of the MDP with goals and hazards terminal (entering one ends
    /// the episode with `terminated`), wrapped in a [`TimeLimit`] of the horizon (the `H`-th step
    /// ends it with `truncated` unless it terminated).
    pub fn env(&self) -> Result<GridworldEnv, EnvError> {
        let env = MdpEnv::new(Arc::clone(&self.mdp)).with_terminal(self.terminal.clone())?;
        Ok(TimeLimit::new(env, self.mdp.horizon())?)
    }

    /// Fraction of the graph edges between non-absorbing states whose two states take the same
    /// action under `policy` (see [`smoothness`]; the actions in absorbing states are
    /// irrelevant, so their edges are left out).
    pub fn smoothness(&self, policy: &DeterministicPolicy) -> Result<f64, EnvError> {
        self.check_policy(policy)?;
        let active: Vec<bool> = self.terminal.iter().map(|&t| !t).collect();
        smoothness(&self.graph, policy.actions(), &active)
    }

    /// [`Gridworld::smoothness`] averaged over the steps `t = 0, …, H − 1` of a non-stationary
    /// policy.
    pub fn mean_smoothness(
        &self,
        policy: &NonStationaryPolicy<DeterministicPolicy>,
    ) -> Result<f64, EnvError> {
        let values = policy
            .rules()
            .iter()
            .map(|rule| self.smoothness(rule))
            .collect::<Result<Vec<f64>, EnvError>>()?;
        Ok(values.iter().sum::<f64>() / values.len() as f64)
    }

    /// The layout, one line per row (top row first), cells separated by spaces: `#` wall,
    /// `.` free, `G` goal, `X` hazard.
    pub fn render_layout(&self) -> String {
        self.render_with(|kind, _| kind.symbol())
    }

    /// A deterministic policy drawn as arrows (`↑ → ↓ ←`), one line per row (top row first),
    /// cells separated by spaces; walls, goals and hazards show their symbols (`#`, `G`, `X`).
    /// Errors: a policy of the wrong shape.
    pub fn render_policy(&self, policy: &DeterministicPolicy) -> Result<String, EnvError> {
        self.check_policy(policy)?;
        Ok(self.render_with(|kind, s| match (kind, s) {
            (CellKind::Free, Some(s)) => Move::ALL[policy.action(s)].arrow(),
            (kind, _) => kind.symbol(),
        }))
    }

    /// Reads back a policy drawn by [`Gridworld::render_policy`]: `height` non-empty lines of
    /// `width` whitespace-separated symbols, an arrow (`↑ → ↓ ←` or `^ > v <`) on every free
    /// cell and the cell's own symbol on walls, goals and hazards. Absorbing states get
    /// [`Move::North`] (action 0), so a policy that takes action 0 there round-trips exactly.
    pub fn parse_policy(&self, text: &str) -> Result<DeterministicPolicy, EnvError> {
        let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        if lines.len() != self.height {
            return Err(EnvError::param(
                "policy text",
                format!("{} rows", lines.len()),
                format!("the grid has {} rows", self.height),
            ));
        }
        let mut actions = vec![0u32; self.num_states()];
        for (y, line) in lines.iter().enumerate() {
            let mut tokens = line.split_whitespace();
            for x in 0..self.width {
                let token = tokens.next().ok_or_else(|| {
                    EnvError::param(
                        "policy text",
                        format!("row {y}: {x} symbols"),
                        format!("the grid has {} columns", self.width),
                    )
                })?;
                let kind = self.cell_kind(x, y).unwrap_or(CellKind::Wall);
                let mut chars = token.chars();
                let symbol = match (chars.next(), chars.next()) {
                    (Some(c), None) => Some(c),
                    _ => None,
                };
                // The action read off a free cell; absorbing cells take action 0.
                let ok = match (kind, symbol) {
                    (CellKind::Free, Some(c)) => Move::from_arrow(c),
                    (kind, Some(c)) if c == kind.symbol() => Some(Move::North),
                    _ => None,
                };
                if let (Some(m), Some(s)) = (ok, self.state(x, y)) {
                    actions[s] = m.index() as u32;
                }
                if ok.is_none() {
                    let expected = if kind == CellKind::Free {
                        "an arrow (↑ → ↓ ← or ^ > v <)".to_string()
                    } else {
                        format!("`{}` ({kind:?} cell)", kind.symbol())
                    };
                    return Err(EnvError::param(
                        "policy text",
                        format!("`{token}` at ({x}, {y})"),
                        format!("expected {expected}"),
                    ));
                }
            }
            if let Some(extra) = tokens.next() {
                return Err(EnvError::param(
                    "policy text",
                    format!("`{extra}` in row {y}"),
                    format!("the grid has {} columns", self.width),
                ));
            }
        }
        Ok(DeterministicPolicy::new(NUM_MOVES, actions)?)
    }

    fn render_with(&self, mut symbol: impl FnMut(CellKind, Option<usize>) -> char) -> String {
        let mut out = String::with_capacity(self.height * (2 * self.width + 1) * 3);
        for y in 0..self.height {
            for x in 0..self.width {
                if x > 0 {
                    out.push(' ');
                }
                let kind = self.cell_kind(x, y).unwrap_or(CellKind::Wall);
                out.push(symbol(kind, self.state(x, y)));
            }
            out.push('\n');
        }
        out
    }

    fn check_policy(&self, policy: &DeterministicPolicy) -> Result<(), EnvError> {
        if policy.num_states() != self.num_states() {
            return Err(RlError::LengthMismatch {
                what: "policy states (the gridworld's free cells)",
                expected: self.num_states(),
                got: policy.num_states(),
            }
            .into());
        }
        if policy.num_actions() != NUM_MOVES {
            return Err(RlError::LengthMismatch {
                what: "policy actions (the four moves)",
                expected: NUM_MOVES,
                got: policy.num_actions(),
            }
            .into());
        }
        Ok(())
    }
}

impl fmt::Display for Gridworld {
    /// The layout ([`Gridworld::render_layout`]).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.render_layout())
    }
}

/// The smoothness of an action assignment over a graph: among the edges `{i, j}` with both ends
/// active, the fraction with `actions[i] = actions[j]`. 1 when no edge qualifies (nothing
/// disagrees). Errors: `actions` or `active` not one entry per node.
///
/// For a gridworld's optimal policy at `t = 0` this is the measure that tells the two families
/// apart: a smoothness prior over the graph (a Potts kernel) is right where it is high.
pub fn smoothness(graph: &Graph, actions: &[u32], active: &[bool]) -> Result<f64, EnvError> {
    let n = graph.num_nodes();
    if actions.len() != n {
        return Err(RlError::LengthMismatch {
            what: "actions (one per graph node)",
            expected: n,
            got: actions.len(),
        }
        .into());
    }
    if active.len() != n {
        return Err(RlError::LengthMismatch {
            what: "activity flags (one per graph node)",
            expected: n,
            got: active.len(),
        }
        .into());
    }
    let (mut edges, mut agree) = (0usize, 0usize);
    for (i, j, _) in graph.edges() {
        let (i, j) = (i as usize, j as usize);
        if active[i] && active[j] {
            edges += 1;
            agree += usize::from(actions[i] == actions[j]);
        }
    }
    Ok(if edges == 0 {
        1.0
    } else {
        agree as f64 / edges as f64
    })
}

/// The two seeded gridworld families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum GridFamily {
    /// Optimal policy uniform over large regions. Two adjacent edges of the grid (a random
    /// corner's row and column) are goal cells, one reward per edge drawn from `U(1, 2)` (the
    /// shared corner cell belongs to the row); there are no walls and no step reward. With
    /// `γ < 1` each cell weighs the reward of an edge against its discounting over the distance
    /// (about `γ^d · g`), so at `t = 0` every cell moves straight towards one of the two edges:
    /// two uniform regions split by one staircase line. The moves off an edge's axis only delay
    /// the goal, so they are strictly worse and the optimum has no ties.
    Smooth,
    /// Optimal policy that changes from cell to cell: a dense reward map with entry rewards
    /// drawn i.i.d. from `U(−1, 1)` and no goals or walls. Each cell heads for its best nearby
    /// cell, and neighbouring cells have unrelated best neighbours.
    Rough,
}

/// Parameters of a seeded gridworld family ([`GridFamily`]), checked by
/// [`GridFamilyParams::check`].
///
/// Defaults: `slip = 0.1`; `γ = 0.95` for [`GridFamily::Smooth`] and `γ = 0.5` for
/// [`GridFamily::Rough`] (a short-sighted agent, so each cell's best move depends on its own
/// neighbourhood); `H = width + height`, enough to reach the far goal edge from every cell;
/// start uniform over the non-absorbing cells.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridFamilyParams {
    family: GridFamily,
    width: usize,
    height: usize,
    slip: f64,
    gamma: f64,
    horizon: usize,
}

/// Family parameters that passed [`GridFamilyParams::check`];
/// [`ValidGridFamilyParams::sample`] draws a gridworld.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidGridFamilyParams(GridFamilyParams);

impl GridFamilyParams {
    /// A family of `width × height` grids; see the type's docs for the defaults.
    pub fn new(family: GridFamily, width: usize, height: usize) -> Self {
        GridFamilyParams {
            family,
            width,
            height,
            slip: 0.1,
            gamma: match family {
                GridFamily::Smooth => 0.95,
                GridFamily::Rough => 0.5,
            },
            horizon: width.saturating_add(height),
        }
    }

    /// [`GridFamily::Smooth`] grids of `width × height`.
    pub fn smooth(width: usize, height: usize) -> Self {
        GridFamilyParams::new(GridFamily::Smooth, width, height)
    }

    /// [`GridFamily::Rough`] grids of `width × height`.
    pub fn rough(width: usize, height: usize) -> Self {
        GridFamilyParams::new(GridFamily::Rough, width, height)
    }

    /// The slip probability, in `[0, 0.75)` (from 3/4 on, a move is no likelier to go where it
    /// is aimed than elsewhere).
    pub fn slip(mut self, slip: f64) -> Self {
        self.slip = slip;
        self
    }

    /// The discount factor, in `(0, 1)`: discounting makes the shorter way strictly better, so
    /// the optimum has no ties.
    pub fn gamma(mut self, gamma: f64) -> Self {
        self.gamma = gamma;
        self
    }

    /// The horizon `H ≥ 1`.
    pub fn horizon(mut self, horizon: usize) -> Self {
        self.horizon = horizon;
        self
    }

    /// Validates: `width, height ≥ 2` (the smooth family needs a cell off its goal edges) and at
    /// most `u32::MAX` cells, `slip ∈ [0, 0.75)`, `γ ∈ (0, 1)`, `H ≥ 1`.
    pub fn check(self) -> Result<ValidGridFamilyParams, EnvError> {
        if self.width < 2 || self.height < 2 {
            return Err(EnvError::param(
                "width × height",
                format!("{} × {}", self.width, self.height),
                "family grids need at least 2 columns and 2 rows",
            ));
        }
        if self
            .width
            .checked_mul(self.height)
            .is_none_or(|c| c > u32::MAX as usize)
        {
            return Err(EnvError::param(
                "width × height",
                format!("{} × {}", self.width, self.height),
                "more than u32::MAX cells",
            ));
        }
        if !(0.0..0.75).contains(&self.slip) {
            return Err(EnvError::param(
                "slip",
                self.slip,
                "family grids need slip in [0, 0.75)",
            ));
        }
        if !(self.gamma > 0.0 && self.gamma < 1.0) {
            return Err(EnvError::param(
                "gamma",
                self.gamma,
                "family grids need γ in (0, 1) so that the optimum has no ties",
            ));
        }
        if self.horizon == 0 {
            return Err(EnvError::param("horizon", 0, "must be ≥ 1"));
        }
        Ok(ValidGridFamilyParams(self))
    }
}

impl ValidGridFamilyParams {
    /// The parameters.
    pub fn params(&self) -> &GridFamilyParams {
        &self.0
    }

    /// Draws a gridworld of the family (see [`GridFamily`] for what is random). The same seed
    /// gives the same gridworld.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Result<Gridworld, EnvError> {
        let p = &self.0;
        let (w, h) = (p.width, p.height);
        let mut params = GridworldParams::new(w, h)
            .slip(p.slip)
            .gamma(p.gamma)
            .horizon(p.horizon);
        match p.family {
            GridFamily::Smooth => {
                // The corner: which row (top or bottom) and which column (left or right).
                let row = if rng.random_bool(0.5) { 0 } else { h - 1 };
                let col = if rng.random_bool(0.5) { 0 } else { w - 1 };
                let row_reward = rng.random_range(1.0..2.0);
                let col_reward = rng.random_range(1.0..2.0);
                for x in 0..w {
                    params = params.goal(x, row, row_reward);
                }
                for y in (0..h).filter(|&y| y != row) {
                    params = params.goal(col, y, col_reward);
                }
            }
            GridFamily::Rough => {
                let map = (0..w * h).map(|_| rng.random_range(-1.0..1.0)).collect();
                params = params.cell_rewards(map);
            }
        }
        params.check()?.build()
    }
}
