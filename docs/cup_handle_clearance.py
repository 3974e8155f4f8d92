#!/usr/bin/env python3
"""How near each executed grasp's pads come to the paper cup's handle.

Usage: python3 docs/cup_handle_clearance.py DIR/results.jsonl ...

Reads the suite's outcome lines (the executed grasp and the cup's settled
pose `target.world_from_object`; evaluation only) and samples both pads
(26 x 36 mm, their face and 6 mm behind it) in the cup's frame. The
catalogue cup's handle is a tube of 4.5 mm (radial) by 7 mm (across)
along the arc x = 0.038 + 0.026 cos t, z = 0.048 + 0.026 sin t, y = 0,
t in [-pi/2, pi/2] (`src/scene/catalogue.rs`). The metric is the least
elliptic norm (dr / 5.5 mm, dy / 8 mm) of a pad sample about that arc:
at most 1 means a pad within about 1 mm of the handle ("MEETS").
"""
import json,sys,math
def R_of(qx,qy,qz,qw):
    x,y,z,w=qx,qy,qz,qw
    return [[1-2*(y*y+z*z),2*(x*y-z*w),2*(x*z+y*w)],[2*(x*y+z*w),1-2*(x*x+z*z),2*(y*z-x*w)],[2*(x*z-y*w),2*(y*z+x*w),1-2*(x*x+y*y)]]
ts=[-math.pi/2+math.pi*i/199 for i in range(200)]
arc=[(0.038+0.026*math.cos(t),0.0,0.048+0.026*math.sin(t)) for t in [-math.pi/2+math.pi*i/199 for i in range(200)]]
def cross(a,b): return (a[1]*b[2]-a[2]*b[1],a[2]*b[0]-a[0]*b[2],a[0]*b[1]-a[1]*b[0])
for f in sys.argv[1:]:
  for l in open(f):
    r=json.loads(l)['outcome']; name=r['scene'].split('/')[-1]
    if not name.startswith('cup'): continue
    if not r.get('grasp'): print(name, r['seed'], r['model'], 'no grasp:', (r['failure'] or '')[:60]); continue
    g=r['grasp']; t=r['target']['world_from_object']; R=R_of(*t[3:7]); p0=t[:3]
    z=g['approach']; y=g['closing_axis']; x=cross(y,z); c=g['position_m']; w=g['width_m']
    best=1e9
    for side in (-1,1):
      for i in range(7):
        u=-0.013+0.026*i/6
        for j in range(9):
          v=-0.018+0.036*j/8
          for d in (0.0,0.006):
            q=[c[k]+y[k]*side*(w/2+d)+x[k]*u+z[k]*v-p0[k] for k in range(3)]
            qo=[sum(R[m][k]*q[m] for m in range(3)) for k in range(3)]
            for ti,a in zip(ts,arc):
                d=[qo[k]-a[k] for k in range(3)]
                dr=d[0]*math.cos(ti)+d[2]*math.sin(ti); dy=d[1]
                e=math.hypot(dr/0.0055, dy/0.008)
                if e<best: best=e
    print(name, r['seed'], r['model'], 'success' if r['success'] else (r['failure'] or '')[:60], 'handle metric %.2f (<=1: within 1 mm of the handle)'%best, 'MEETS' if best<=1 else 'clear')
