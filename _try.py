import sys, time, numpy as np
from verify.pipeline import prepare
import codegen
from codegen.host import HostController
st = prepare(sys.argv[1], duration=0.1); law = st.law
art = codegen.emit(law, "/tmp/certbuild_"+law.name, prefix=st.cfg["codegen"]["prefix"], target=False)
h = HostController(art); rng = np.random.default_rng(0); worst=0; worst_d=0; neg=0
for i in range(300):
    x = rng.normal(size=law.nx)*0.5; r = rng.normal(size=law.nr)*0.5
    z = np.clip(law.z0 + 0.01*rng.normal(size=law.nz)*np.abs(law.z0+1), law.z_min, law.z_max)
    mn = law.numpy_certificate(x,r,z); mc = h.certificate(x,r,z); md = law.margin(x,r,z)
    neg += mn<0
    worst=max(worst, abs(mn-mc)/(1+abs(mn))); worst_d=max(worst_d, abs(mn-md)/(1+abs(mn)))
print("worst C rel", worst, "casadi-vs-numpy", worst_d, "neg", neg)
