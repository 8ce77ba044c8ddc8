"""The Qt window, its widgets and one worker module per thread (the only package that imports Qt)."""

import OpenGL

# PyOpenGL checks glGetError after every call by default; the 3D view makes hundreds of calls
# a frame on the GUI thread, and the checks were about a tenth of its drawing time.
OpenGL.ERROR_CHECKING = False
