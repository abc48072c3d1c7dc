site_name: treesph
site_description: A TreeSPH code in the style of GADGET-2 (Python + Numba)
docs_dir: docs
site_dir: site
use_directory_urls: false
nav:
  - Home: index.md
  - Running: running.md
  - Parameters: parameters.md
  - Methods:
      - Gravity: gravity.md
      - SPH: hydro.md
      - Integrator: integrator.md
      - External potentials: external.md
      - Exact solutions: exact_solutions.md
      - Hydro initial conditions: hydro_ics.md
      - Cosmology: cosmology.md
      - Relaxed initial conditions: relaxation.md
  - Data:
      - Snapshots: snapshots.md
      - GADGET interoperability: gadget_interop.md
      - Restarts: restarts.md
      - Determinism: determinism.md
      - Rendering: rendering.md
  - Validation:
      - Sod, Sedov, Noh: hydro_validation.md
      - Quick report: validation_quick.md
      - Full report: validation.md
      - Evrard vs GADGET-2: evrard.md
  - Benchmarks:
      - Gravity: benchmarks/gravity.md
      - SPH: benchmarks/hydro.md
      - N-body run: benchmarks/nbody_run.md
      - Rendering: benchmarks/render.md
  - API:
      - Index: api/index.md
      - treesph.gravity: api/treesph.gravity.md
      - treesph.hydro: api/treesph.hydro.md
      - treesph.hydro.eos: api/treesph.hydro.eos.md
      - treesph.kernels: api/treesph.kernels.md
      - treesph.integrator: api/treesph.integrator.md
      - treesph.simulation: api/treesph.simulation.md
      - treesph.external: api/treesph.external.md
      - treesph.particles: api/treesph.particles.md
      - treesph.ics: api/treesph.ics.md
      - treesph.exact: api/treesph.exact.md
      - treesph.io: api/treesph.io.md
      - treesph.render: api/treesph.render.md
      - treesph.track: api/treesph.track.md
      - treesph.units: api/treesph.units.md
      - treesph.config: api/treesph.config.md
      - treesph.nbody: api/treesph.nbody.md
      - treesph.plots: api/treesph.plots.md
      - treesph.profiles: api/treesph.profiles.md
      - treesph.movie: api/treesph.movie.md
      - treesph.cosmology: api/treesph.cosmology.md
      - treesph.comoving: api/treesph.comoving.md
      - treesph.power_spectrum: api/treesph.power_spectrum.md
