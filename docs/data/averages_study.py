"""Score every late save point's 3-point weight average of runs kept with keep_snapshots.

Usage, from the workspace: python3 docs/data/averages_study.py OUT.jsonl RUN_DIR...
One JSON row per snapshot and kind (the snapshot alone, the average of it and the two
snapshots before), each evaluated at vx* 0.5 on seeds 2000-2007 ("sel") and 1000-1009
("off"). See docs/notebook/2026-12-24-the-best-of-the-averages.md.
"""
import json, subprocess, sys, glob, re
EVAL="target/release/eval"; LEARNER="target/release/learner"
out=open(sys.argv[1],"a")
def ev(f, seed, n):
    p=subprocess.run([EVAL,f,"--vx","0.5","--seeds",str(n),"--seed",str(seed),"--no-plots","--threads","2","--out","/tmp/evout"],capture_output=True,text=True)
    for l in p.stdout.splitlines():
        if l.startswith('{"action'):
            d=json.loads(l); return dict(vx=d["vx"],vy=d["vy"],wz=d["wz"],falls=d["falls"])
    raise RuntimeError(p.stderr[-500:])
for run in sys.argv[2:]:
    snaps=sorted(glob.glob(run+"/snapshots/policy_*.safetensors"))
    its=[int(re.search(r"(\d+)\.safetensors",s).group(1)) for s in snaps]
    last=its[-1]
    for i,(it,s) in enumerate(zip(its,snaps)):
        if it < 0.4*last: continue
        cands=[("single",s)]
        if i>=2:
            a=f"/tmp/avg.safetensors"
            subprocess.run([LEARNER,"average","--out",a]+snaps[i-2:i+1],check=True,capture_output=True)
            cands.append(("avg3",a))
        for kind,f in cands:
            r=dict(run=run,it=it,kind=kind,sel=ev(f,2000,8),off=ev(f,1000,10))
            out.write(json.dumps(r)+"\n"); out.flush()
