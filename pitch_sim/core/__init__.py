"""core: the pitch axis and its mathematics (ROS-free).

The plant I·θ'' + c·θ' + k·θ = u and its closed forms (``model``), classical RK4 and its
exact linear map — the one step function ``integrator.Stepper.step`` — (``integrator``), the
response of such a sampled linear map to an input sequence (``linear_response``), the
input moment profiles (``inputs``), the PD(+I) law of eq. (4) (``control``), the sampled loop
as one linear map with its stability and DC gain (``closed_loop``), the parameter tables of
every node (``parameters``) and scenario files (``scenario``). SI units, radians, a positive
moment increases θ. May import ``base`` only.
"""
