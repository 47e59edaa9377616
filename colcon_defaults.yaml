# Read by colcon (colcon-defaults) when it runs in this directory: colcon
# stops at the top-level package.xml and would never look inside
# weld_interfaces/, so name both packages' folders.
# In a workspace (ws/src/<this repo>) pass the paths instead:
#   colcon build --base-paths src/<repo> src/<repo>/weld_interfaces
build:
  base-paths: [".", "weld_interfaces"]
list:
  base-paths: [".", "weld_interfaces"]
graph:
  base-paths: [".", "weld_interfaces"]
info:
  base-paths: [".", "weld_interfaces"]
test:
  base-paths: [".", "weld_interfaces"]
