"""The project's named choices, each spelled once: the paper's systems, the layer's end and side
conditions, the films at finite width, the 3D reference's fluid models, layer solvers, coupling
schemes and fluid side walls, and the mesh levels. ehd_reduced, geo and ehd3d take them from
here (standard library only; nothing imported)."""

#: the paper's dimensional systems (its Tables I and II: ehd_reduced.params)
SYSTEMS = ("table1", "table2")
#: the layer's end faces x = -L, L: on rollers (u_x = 0, the scenes' default), free, clamped
ENDS = ("rollers", "free", "clamped")
#: the layer's side faces z = +-W at finite width: free (the default), clamped, on rollers (u_z = 0)
SIDES = ("free", "clamped", "rollers")
#: the reduced film at finite width: the pressure uniform across the span, or the film's Reynolds
#: equation over (x, z)
FILMS = ("averaged", "span")
#: the 3D reference's fluid: Navier-Stokes, Stokes, or a Reynolds film on the interface
FLUID_MODELS = ("navier-stokes", "stokes", "lubrication")
#: the 3D reference's layer solver ("auto": ldlt where it fits in memory, else iterative)
LAYER_SOLVERS = ("auto", "ldlt", "direct", "iterative")
#: the coupling schemes on the interface (ehd3d.coupling)
COUPLINGS = ("iqn-ils", "aitken")
#: the fluid's side walls z = +-W (3D)
FLUID_SIDES = ("no-slip",)
#: the mesh levels, each refining every direction of the previous one by 2
LEVELS = ("coarse", "medium", "fine", "finer", "finest")
