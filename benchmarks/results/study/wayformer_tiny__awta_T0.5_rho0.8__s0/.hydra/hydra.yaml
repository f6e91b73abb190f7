hydra:
  run:
    dir: ${paths.output_dir}/runs/${now:%Y-%m-%d_%H-%M-%S-%f}
  sweep:
    dir: /work/main/benchmarks/results/study
    subdir: wayformer_tiny__awta_T0.5_rho0.8__s0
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
  mode: MULTIRUN
  searchpath: []
  callbacks: {}
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.sweep.dir=/work/main/benchmarks/results/study
    - hydra.sweep.subdir=wayformer_tiny__awta_T0.5_rho0.8__s0
    - hydra.mode=MULTIRUN
    task:
    - model=wayformer_tiny
    - loss=awta
    - seed=0
    - paths.data_dir=/work/main/data/study
    - data=synthetic
    - data.synthetic.seed=0
    - data.synthetic.train_scenes=500
    - data.synthetic.val_scenes=120
    - trainer.max_epochs=10
    - trainer.enable_progress_bar=False
    - trainer.enable_model_summary=False
    - logger=csv
    - callbacks.plots=null
    - loss.T0=0.5
    - loss.rho=0.8
    - loss.schedule=exp
  job:
    name: train
    chdir: false
    override_dirname: callbacks.plots=null,data.synthetic.seed=0,data.synthetic.train_scenes=500,data.synthetic.val_scenes=120,data=synthetic,logger=csv,loss.T0=0.5,loss.rho=0.8,loss.schedule=exp,loss=awta,model=wayformer_tiny,seed=0,trainer.enable_model_summary=False,trainer.enable_progress_bar=False,trainer.max_epochs=10
    id: '0'
    num: 0
    config_name: train
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys:
        - run_dir
        - run_name
        - ckpt_path
        - paths.data_dir
        - paths.output_dir
        - data.train_dir
        - data.val_dir
        - data.test_dir
        - trainer.devices
        - trainer.num_nodes
        - data.num_workers
        - hydra/launcher
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /work/main
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /work/main/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: /work/main/benchmarks/results/study/wayformer_tiny__awta_T0.5_rho0.8__s0
    choices:
      experiment: null
      logger: csv
      trainer: cpu
      loss: awta
      model: wayformer_tiny
      data: synthetic
      paths: default
      optim: wayformer_tiny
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
