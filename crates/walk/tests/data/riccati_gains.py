# Reference preview gains from SciPy (independent Riccati solver) for tests/preview_gains.rs.
# Usage: python3 crates/walk/tests/data/riccati_gains.py [z_c]   (needs numpy, scipy)
import numpy as np, scipy.linalg as sl, sys
T=0.005; zc=float(sys.argv[1]) if len(sys.argv)>1 else 0.814; g=9.81; Q=1.0; R=1e-6; N=320
A=np.array([[1,T,T*T/2],[0,1,T],[0,0,1]]); B=np.array([[T**3/6],[T*T/2],[T]]); C=np.array([[1,0,-zc/g]])
At=np.block([[np.eye(1), C@A],[np.zeros((3,1)), A]]); Bt=np.vstack([C@B, B]); Qt=np.zeros((4,4)); Qt[0,0]=Q
P=sl.solve_discrete_are(At,Bt,Qt,np.array([[R]]))
S=R+(Bt.T@P@Bt)[0,0]
K=(Bt.T@P@At)/S
Gi=K[0,0]; Gx=K[0,1:]
Ac=At-Bt@K
X=-Ac.T@P[:,[0]]
Gp=[-Gi]
for j in range(1,N):
    Gp.append((Bt.T@X)[0,0]/S); X=Ac.T@X
res=np.linalg.norm(At.T@P@At - At.T@P@Bt@Bt.T@P@At/S + Qt - P)/np.linalg.norm(P)
np.set_printoptions(precision=17)
print("P",P); print("res",res)
print("Gi %.15e"%Gi); print("Gx", ["%.15e"%v for v in Gx])
for j in [1,2,10,50,100,200,320]: print("Gp(%d) %.15e"%(j,Gp[j-1]))
print("sumGp %.15e"%sum(Gp))
