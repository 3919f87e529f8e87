#!/usr/bin/env python3
"""SPlisHSPlasH (pysplishsplash 2.19, the DFSPH authors' code) on the resting tank of scenes/hydrostatic_2d.toml (issue 14).

1 m wide 2D tank (sim2D), 0.5 m of water, closed no-slip box one radius outside warpsph's wall, nu = 0.01 m^2/s on the
fluid and the walls, DFSPH with warpsph's tolerances (0.05 % density, 0.1 % divergence, 2 to 100 iterations), CFL factor 1,
dt_max 5 ms. Settles at the CFL step for SETTLE s, then runs WINDOW s at fixed DT (0: the CFL step); prints max |v| every
0.1 s and the largest over the window. Run it with the peer's own Python (the venv that
../shared/peers/splishsplash_dambreak.py creates), preloading the system's libGLdispatch:

  LD_PRELOAD=/lib/x86_64-linux-gnu/libGLdispatch.so.0 ~/.cache/warpsph-peers/splishsplash/bin/python \
      scripts/compare_rest_peer.py RADIUS SETTLE WINDOW DT      e.g. 0.025 1.5 8.5 0
"""
import json, os, sys, time, tempfile
import numpy as np
import pysplishsplash as sph
r, settle, window, fixed = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
extra = json.loads(sys.argv[5]) if len(sys.argv) > 5 else {}
data = os.path.join(os.path.dirname(sys.executable), "data")
lo, hi = np.array([0.0, 0.0]) - r, np.array([1.0, 1.0]) + r
cfg = {"sim2D": True, "particleRadius": r, "simulationMethod": 4, "gravitation": [0, -9.81, 0],
       "timeStepSize": 1e-3, "cflMethod": 1, "cflFactor": 1.0, "cflMaxTimeStepSize": 0.005,
       "boundaryHandlingMethod": 0, "enableVTKExport": False, "enablePartioExport": False,
       "DFSPH": {"minIterations": 2, "maxIterations": 100, "maxError": 0.05, "maxIterationsV": 100, "maxErrorV": 0.1,
                 "enableDivergenceSolver": True}}
cfg.update(extra.get("Configuration", {}))
mat = {"id": "Fluid", "density0": 1000, "viscosityMethod": 1, "Standard viscosity": {"viscosity": 0.01, "viscosityBoundary": 0.01}}
mat.update(extra.get("Material", {}))
scene = {"Configuration": cfg, "Materials": [mat],
         "RigidBodies": [{"geometryFile": os.path.join(data, "models", "UnitBox.obj"), "translation": [*((lo + hi) / 2).tolist(), 0.0],
                          "rotationAxis": [1, 0, 0], "rotationAngle": 0, "scale": [*(hi - lo).tolist(), 1.0], "isDynamic": False,
                          "isWall": True, "samplingMode": 1, "mapInvert": True, "mapThickness": 0.0, "mapResolution": [20, 20, 4]}],
         "FluidBlocks": [{"denseMode": 0, "start": [-r, -r, -0.5], "end": [1.0 + r, 0.5 + r, 0.5], "translation": [0, 0, 0], "scale": [1, 1, 1]}]}
tmp = tempfile.mkdtemp()
path = os.path.join(tmp, "rest.json"); open(path, "w").write(json.dumps(scene))
base = sph.Exec.SimulatorBase()
end = settle + window
base.init(sceneFile=path, useGui=False, useCache=False, stopAt=end, outputDir=os.path.join(tmp, "out"), initialPause=False)
base.initSimulation()
base.setValueFloat(base.STOP_AT, end)
state = {"switched": False, "peak": 0.0, "next": 0.1, "steps": 0, "bucket": 0.0}
def cb():
    sim = sph.Simulation.getCurrent(); tm = sph.TimeManager.getCurrent()
    f = sim.getFluidModel(0)
    n = f.numActiveParticles()
    v = np.array(f.getFieldBuffer("velocity"), copy=False)[:n]
    t = tm.getTime()
    s = float(np.linalg.norm(v, axis=1).max())
    state["bucket"] = max(state["bucket"], s)
    if t >= settle:
        if not state["switched"]:
            state["switched"] = True
            print(f"settled t={t:.3f} n={n} max|v| {s:.3e} dt {tm.getTimeStepSize():.2e}", flush=True)
            if fixed > 0:
                sim.setValueInt(sim.CFL_METHOD, 0)
                tm.setTimeStepSize(fixed)
        else:
            state["peak"] = max(state["peak"], s); state["steps"] += 1
    if t >= state["next"]:
        rms = float(np.sqrt(np.mean(np.sum(v**2, axis=1))))
        print(f"t {t:.2f} dt {tm.getTimeStepSize():.2e} max|v| over last 0.1s {state['bucket']:.3e} now {s:.3e} RMS {rms:.3e}", flush=True)
        state["next"] += 0.1; state["bucket"] = 0.0
base.setTimeStepCB(cb)
t0 = time.time(); base.runSimulation()
print(f"PEER r={r} fixed_dt={fixed} window {window}s steps {state['steps']}: largest max|v| {state['peak']:.3e} m/s; {time.time()-t0:.0f}s wall")
base.cleanup()
