hydra:
  run:
    dir: outputs/safe_control/${env.name}/${algorithm.name}/${now:%Y-%m-%d_%H-%M-%S_%f}
  sweep:
    dir: /work/bench3/benchmarks/results/smdpo_search/runs
    subdir: trial_${digest:${hydra.job.override_dirname}}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 0
      consider_prior: true
      prior_weight: 1.0
      consider_magic_clip: true
      consider_endpoints: false
      n_startup_trials: 6
      n_ei_candidates: 24
      multivariate: false
      warn_independent_sampling: true
    _target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper
    direction: maximize
    storage: null
    study_name: smdpo_halfcheetah_velocity
    n_trials: 16
    n_jobs: 1
    search_space: null
    params:
      algorithm.primal.eta: tag(log, interval(0.1, 3.0))
      algorithm.primal.kl_estimator: choice(ratio, log_ratio)
      algorithm.primal.clip_epsilon: interval(0.1, 0.3)
      algorithm.actor_optimizer.lr: tag(log, interval(1.0e-4, 3.0e-3))
      algorithm.epochs: choice(5, 10, 20)
      algorithm.minibatch_size: choice(100, 250, 1000)
      algorithm.target_kl: choice(0.02, 0.05)
      algorithm.lagrangian.rescale: choice(true, false)
    custom_search_space: null
  help:
    app_name: ${hydra.job.name}
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath:
  - pkg://torchrl_cmdp.conf
  - pkg://reproduction.conf
  callbacks:
    sweep_summary:
      _target_: reproduction.launchers.SweepSummary
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.sweep.dir=/work/bench3/benchmarks/results/smdpo_search/runs
    - hydra.mode=MULTIRUN
    task:
    - algorithm.primal.eta=1.8190305526601964
    - algorithm.primal.kl_estimator=log_ratio
    - algorithm.primal.clip_epsilon=0.22868670848246211
    - algorithm.actor_optimizer.lr=0.0006398397708387098
    - algorithm.epochs=20
    - algorithm.minibatch_size=250
    - algorithm.target_kl=0.02
    - algorithm.lagrangian.rescale=True
    - +search=smdpo
  job:
    name: safe_control
    chdir: null
    override_dirname: +search=smdpo,algorithm.actor_optimizer.lr=0.0006398397708387098,algorithm.epochs=20,algorithm.lagrangian.rescale=True,algorithm.minibatch_size=250,algorithm.primal.clip_epsilon=0.22868670848246211,algorithm.primal.eta=1.8190305526601964,algorithm.primal.kl_estimator=log_ratio,algorithm.target_kl=0.02
    id: '14'
    num: 14
    config_name: safe_control
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/bench3
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/bench3/recipes/config/safe_control
      schema: file
      provider: main
    - path: torchrl_cmdp.conf
      schema: pkg
      provider: hydra.searchpath in main
    - path: reproduction.conf
      schema: pkg
      provider: hydra.searchpath in main
    - path: ''
      schema: structured
      provider: schema
    output_dir: /work/bench3/benchmarks/results/smdpo_search/runs/trial_326edcf0a63615c4
    choices:
      search: smdpo
      algorithm: smdpo
      env: halfcheetah_velocity
      hyperparameters@algorithm: neural_smdpo
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: optuna
      hydra/sweeper/sampler: tpe
      hydra/launcher: basic
      hydra/output: default
  verbose: false
