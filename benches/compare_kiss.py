#!/usr/bin/env python3
"""Map building side by side with KISS-ICP (PyPI `kiss-icp`) on a simulated walk, same run:
scans per second and ATE against the true poses (positions after a rigid alignment).
priormap's time includes reading the scans; KISS-ICP's does not (they are read first).

    priormap simulate scene --out S && priormap simulate lidar-walk --scene S --out W --keep-every 1 --max-scans 130
    python3 benches/compare_kiss.py W
"""
import json, os, subprocess, tempfile
import numpy as np, glob, time, sys
from kiss_icp.kiss_icp import KissICP
from kiss_icp.config import load_config
def read_pcd(p):
    b=open(p,'rb').read(); i=b.index(b'DATA binary\n')+len('DATA binary\n')
    dt=np.dtype([('x','<f4'),('y','<f4'),('z','<f4'),('i','<f4'),('l','<u4'),('t','<i8'),('r','<u2')])
    a=np.frombuffer(b[i:],dtype=dt)
    return np.stack([a['x'],a['y'],a['z']],1).astype(np.float64), a['t']
walk=sys.argv[1]
PRIORMAP=os.environ.get("PRIORMAP_BIN") or os.path.join(os.path.dirname(os.path.abspath(__file__)),"..","target","release","priormap")
def ate(P, Q):
    mp,mq=P.mean(0),Q.mean(0); H=(P-mp).T@(Q-mq); U,S,Vt=np.linalg.svd(H); D=np.eye(3); D[2,2]=np.sign(np.linalg.det(Vt.T@U.T)); R=Vt.T@D@U.T
    e=np.linalg.norm((R@P.T).T+(mq-R@mp)-Q,axis=1)
    return np.sqrt((e**2).mean()), e.max()
with tempfile.TemporaryDirectory() as tmp:
    out=subprocess.run([PRIORMAP,"build",walk+"/scans","--out",tmp+"/map","--poses-out",tmp+"/est.tum","--json"],check=True,capture_output=True,text=True).stdout
    summary=json.loads(out)
    est=np.loadtxt(tmp+"/est.tum")
g=np.loadtxt(walk+'/poses.tum')
r,m=ate(est[:,1:4], g[:len(est),1:4])
ours_rate=summary["scans_per_s"]
# The whole build: odometry, loop closures, pose graph, refinement, merge and tile writing.
build_s=sum(s["seconds"] for s in summary["stages"])
build_rate=summary["scans"]/build_s
print("priormap: %d scans, odometry %.1f scans/s (incl. reading), whole build %.1f scans/s (%.1f s); ATE rmse %.4f max %.4f"%(summary["scans"],ours_rate,build_rate,build_s,r,m))
files=sorted(glob.glob(walk+'/scans/*.pcd'))
data=[read_pcd(f) for f in files]
for deskew in (False, True):
    cfg=load_config(None); cfg.data.max_range=100.0; cfg.data.deskew=deskew
    odo=KissICP(cfg); poses=[]
    t=time.perf_counter()
    for pts,ts in data:
        tn=(ts-ts[0])/1e8
        odo.register_frame(pts, tn.astype(np.float64))
        poses.append(odo.last_pose.copy())
    dt=time.perf_counter()-t
    P=np.array([p[:3,3] for p in poses]); r,m=ate(P, g[:len(P),1:4])
    kiss_rate=len(P)/dt
    print("kiss-icp deskew=%s: %.1f scans/s; ATE rmse %.4f max %.4f; priormap/kiss speed ratio: odometry %.2f, whole build %.2f"%(deskew,kiss_rate,r,m,ours_rate/kiss_rate,build_rate/kiss_rate))
