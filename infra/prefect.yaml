# Prefect deployments for nestcraft. From the repository root:
#   prefect work-pool create nestcraft-local --type process
#   prefect deploy --prefect-file infra/prefect.yaml --all
#   prefect worker start --pool nestcraft-local
# `python flows/deploy.py` serves the same schedules without a work pool under other names (served-...).
# The Dask scheduler is looked up when a run starts (the Prefect Variable `nestcraft-dask-address`, else
# $NESTCRAFT_DASK_ADDRESS in the worker's environment, else a local cluster): nothing is baked in here.
name: nestcraft
prefect-version: 3.9.4

definitions:
  work_pools:
    local: &local
      name: nestcraft-local
      work_queue_name: default
  schedules:
    hourly: &hourly
      cron: "0 * * * *"
      timezone: UTC
    nightly: &nightly
      cron: "30 2 * * *"
      timezone: UTC
    on_change: &on_change
      interval: 120  # seconds: a changed mesh, volume or YAML is rebuilt within about two minutes
  parameters:
    catalog: &catalog
      catalog_dir: catalog
      out_root: build

# The code is the checked-out repository with nestcraft installed (infra/setup.sh); no remote pull.
pull:
  - prefect.deployments.steps.set_working_directory:
      directory: "{{ $PWD }}"

deployments:
  - name: catalog-hourly
    description: Rebuild catalog entries whose meshes, volumes or YAML changed (fingerprint); others are skipped.
    entrypoint: flows/catalog.py:build_catalog
    parameters: *catalog
    schedules:
      - *hourly
    work_pool: *local

  - name: catalog-on-change
    description: Every two minutes, compare each entry's fingerprint with its last build and rebuild only those that changed.
    entrypoint: flows/catalog.py:rebuild_changed
    parameters: *catalog
    schedules:
      - *on_change
    concurrency_limit:  # one check at a time: a run due while one still builds is cancelled, never piled up
      limit: 1
      collision_strategy: CANCEL_NEW
    work_pool: *local

  - name: catalog-nightly-dask
    description: Nightly forced rebuild of the whole catalog with models spread over a Dask cluster (address read at run time).
    entrypoint: flows/deploy.py:build_catalog_dask
    parameters:
      <<: *catalog
      force: true
    schedules:
      - *nightly
    work_pool: *local

  - name: model
    description: Build one catalog entry on demand (pass entry_path).
    entrypoint: flows/build.py:build_model
    work_pool: *local
