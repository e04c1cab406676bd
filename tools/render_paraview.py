"""Render a run's particles with ParaView itself, coloured by <Q^2> (a tool, not a test).

usage: xvfb-run -a pvbatch tools/render_paraview.py RUN_DIR OUT.png [ARRAY] [TIME]

Opens RUN_DIR/particles.xdmf (parsph.io.xdmf) with ParaView's XDMF 2 reader, goes to TIME (default the
last snapshot), shows the particles as points coloured by ARRAY (default Q2, the particle's <Q^2>) with
a colour bar, and saves OUT.png (1200 x 1000). Debian: apt-get install paraview xvfb (pvbatch needs an
X display: xvfb-run gives it one). docs/output.md shows the result for the gdot = 10 start-up.
"""
import sys

from paraview.simple import (ColorBy, GetActiveViewOrCreate, GetAnimationScene, GetColorTransferFunction,
                             GetScalarBar, Render, ResetCamera, SaveScreenshot, Show, XDMFReader)

if len(sys.argv) < 3:
    print(__doc__)
    sys.exit(2)
run_dir, out = sys.argv[1], sys.argv[2]
array = sys.argv[3] if len(sys.argv) > 3 else "Q2"
reader = XDMFReader(FileNames=[f"{run_dir}/particles.xdmf"])
reader.UpdatePipelineInformation()
times = list(reader.TimestepValues) if hasattr(reader.TimestepValues, "__len__") else [reader.TimestepValues]
when = float(sys.argv[4]) if len(sys.argv) > 4 else times[-1]
scene = GetAnimationScene()
scene.UpdateAnimationUsingDataTimeSteps()
scene.AnimationTime = when
view = GetActiveViewOrCreate("RenderView")
view.ViewSize = [1200, 1000]
view.ViewTime = when
view.OrientationAxesVisibility = 0
display = Show(reader, view)
display.SetRepresentationType("Points")
display.PointSize = 4.0
ColorBy(display, ("POINTS", array))
lut = GetColorTransferFunction(array)
display.RescaleTransferFunctionToDataRange(True, False)
bar = GetScalarBar(lut, view)
bar.Title = f"{array} [L0^2]  (t = {when:.4g} lambda_H)"
bar.ComponentTitle = ""
bar.RangeLabelFormat = "%-#6.2e"
bar.LabelFormat = "%-#6.2e"
display.SetScalarBarVisibility(view, True)
view.InteractionMode = "2D"
ResetCamera(view)
Render(view)
SaveScreenshot(out, view, ImageResolution=[1200, 1000])
print(f"wrote {out} ({array} at t = {when:g}, {len(times)} time steps in the file)")
