//! `SearchObserver::executed`: every method reports the policy each episode ran, and that
//! policy, run again, gives the episode's record — what makes a trial's last policy a learned
//! policy worth saving.

use envs::{CartPoleSwingUp, GridFamilyParams, PolicyFeatures};
use policy_search::{
    CartPoleTask, Cem, CemParams, ContinuousSearch, ContinuousTask, EpisodeRecord,
    EpisodicMrfSearch, ExecutedPolicy, MrfSearchParams, Power, PowerParams, SearchObserver,
    TabularMrfSearch, TabularSearchParams,
};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rl_core::{DeterministicPolicy, NonStationaryPolicy, episode_seed, evaluate_policy};

/// Keeps every record and every executed policy, checking they arrive in pairs.
#[derive(Default)]
struct Keep {
    records: Vec<EpisodeRecord>,
    params: Vec<Vec<f64>>,
    actions: Vec<(usize, usize, Vec<u32>)>,
    pending: Option<usize>,
}

impl SearchObserver for Keep {
    fn episode(&mut self, record: &EpisodeRecord) {
        assert_eq!(
            self.pending.take(),
            Some(record.episode),
            "executed before episode"
        );
        self.records.push(record.clone());
    }

    fn executed(&mut self, episode: usize, policy: ExecutedPolicy<'_>) {
        assert_eq!(self.pending, None, "one executed per episode");
        assert_eq!(episode, self.records.len());
        self.pending = Some(episode);
        match policy {
            ExecutedPolicy::Params(p) => self.params.push(p.to_vec()),
            ExecutedPolicy::Actions {
                horizon,
                states,
                actions,
            } => {
                assert_eq!(actions.len(), horizon * states);
                self.actions.push((horizon, states, actions.to_vec()));
            }
        }
    }
}

#[test]
fn continuous_methods_report_the_parameters_each_episode_ran() {
    let task = CartPoleTask::new(CartPoleSwingUp::new(), PolicyFeatures::Paper);
    let methods: Vec<Box<dyn ContinuousSearch>> = vec![
        Box::new(EpisodicMrfSearch::new(
            MrfSearchParams::new().eps(0.1).check().unwrap(),
        )),
        Box::new(EpisodicMrfSearch::new(
            MrfSearchParams::values_only_defaults().check().unwrap(),
        )),
        Box::new(Power::new(PowerParams::default().check().unwrap())),
        Box::new(Cem::new(CemParams::default().check().unwrap())),
    ];
    let (episodes, seed) = (6, 11);
    for m in &methods {
        let mut keep = Keep::default();
        let records = m.run_trial(&task, episodes, seed, &mut keep).unwrap();
        assert_eq!(keep.pending, None);
        assert_eq!(keep.records, records, "{}", m.name());
        assert_eq!(keep.params.len(), episodes, "{}", m.name());
        for (k, (theta, r)) in keep.params.iter().zip(&records).enumerate() {
            assert_eq!(theta.len(), task.param_dim());
            let again = task.rollout(theta, episode_seed(seed, k as u64)).unwrap();
            assert_eq!(again.ret(), r.ret, "{} episode {k}", m.name());
        }
    }
}

#[test]
fn the_tabular_search_reports_the_actions_each_episode_ran() {
    let grid = GridFamilyParams::smooth(4, 4)
        .check()
        .unwrap()
        .sample(&mut ChaCha8Rng::seed_from_u64(5))
        .unwrap();
    let mdp = grid.mdp();
    for params in [
        TabularSearchParams::new(0.05),
        TabularSearchParams::values_only(),
    ] {
        let search = TabularMrfSearch::new(params.check().unwrap());
        let mut keep = Keep::default();
        let records = search
            .run_trial(mdp, &grid.kernel(), 8, 3, &mut keep)
            .unwrap();
        assert_eq!(keep.records, records);
        assert_eq!(keep.actions.len(), records.len());
        for ((horizon, states, actions), r) in keep.actions.iter().zip(&records) {
            assert_eq!((*horizon, *states), (mdp.horizon(), mdp.num_states()));
            let rules = actions
                .chunks(*states)
                .map(|row| DeterministicPolicy::new(mdp.num_actions(), row.to_vec()).unwrap())
                .collect();
            let values = evaluate_policy(mdp, &NonStationaryPolicy::new(rules).unwrap()).unwrap();
            let value: f64 = values.v(0).iter().zip(mdp.init()).map(|(v, p)| v * p).sum();
            assert_eq!(Some(value), r.value);
        }
    }
}
