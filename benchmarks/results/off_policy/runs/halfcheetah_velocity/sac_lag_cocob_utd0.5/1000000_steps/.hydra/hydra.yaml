hydra:
  run:
    dir: /work/bench_off6/benchmarks/results/off_policy/runs/halfcheetah_velocity/sac_lag_cocob_utd0.5/1000000_steps
  sweep:
    dir: multirun/off_policy/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.job.override_dirname}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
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
  mode: RUN
  searchpath:
  - pkg://torchrl_cmdp.conf
  - pkg://reproduction.conf
  callbacks:
    sweep_summary:
      _target_: reproduction.launchers.SweepSummary
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.run.dir=/work/bench_off6/benchmarks/results/off_policy/runs/halfcheetah_velocity/sac_lag_cocob_utd0.5/1000000_steps
    - hydra.mode=RUN
    task:
    - env=halfcheetah_velocity
    - sac=sac_lag_cocob
    - seeds=[1,2,3]
    - iterations=1000
    - network.num_cells=[64,64]
    - checkpoint_every=10
    - algorithm.utd_ratio=0.5
    - resume=true
    - figure=false
    - progress=false
  job:
    name: off_policy
    chdir: null
    override_dirname: algorithm.utd_ratio=0.5,checkpoint_every=10,env=halfcheetah_velocity,figure=false,iterations=1000,network.num_cells=[64,64],progress=false,resume=true,sac=sac_lag_cocob,seeds=[1,2,3]
    id: ???
    num: ???
    config_name: off_policy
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
    cwd: /work/bench_off6
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/bench_off6/recipes/config/safe_control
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
    output_dir: /work/bench_off6/benchmarks/results/off_policy/runs/halfcheetah_velocity/sac_lag_cocob_utd0.5/1000000_steps
    choices:
      sac: sac_lag_cocob
      env: halfcheetah_velocity
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: basic
      hydra/output: default
  verbose: false
