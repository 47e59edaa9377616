# Repair the imported *__rosidl_generator_py targets of the pip ROS wheels.
#
# The wheels are built on a manylinux image; their exported
# export_<pkg>__rosidl_generator_pyExport.cmake files set
#   INTERFACE_INCLUDE_DIRECTORIES "/opt/python/cp311-cp311/include/python3.11;
#                                  /opt/python/.../numpy/_core/include"
# which do not exist on an installing machine, and CMake refuses to generate
# with a target that links to them ("Imported target ... includes non-existent
# path"). weld_fix_pip_wheel_python_targets() walks every imported target of
# this directory whose name ends in __rosidl_generator_py and replaces each
# include directory that does not exist with this interpreter's Python and
# NumPy include directories. Entries that exist (a full ROS install) are kept,
# so there it is a no-op. Nothing outside the build tree is modified.

function(weld_fix_pip_wheel_python_targets)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
  set(_good ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
  get_property(_targets DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  set(_fixed "")
  foreach(_t IN LISTS _targets)
    if(NOT _t MATCHES "__rosidl_generator_py$")
      continue()
    endif()
    get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_new "")
    set(_changed FALSE)
    foreach(_d IN LISTS _dirs)
      if(_d MATCHES "^\\$<" OR EXISTS "${_d}")
        list(APPEND _new "${_d}")
      else()
        set(_changed TRUE)
      endif()
    endforeach()
    if(_changed)
      list(APPEND _new ${_good})
      list(REMOVE_DUPLICATES _new)
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new}")
      list(APPEND _fixed ${_t})
    endif()
  endforeach()
  list(LENGTH _fixed _n)
  if(_n GREATER 0)
    message(STATUS "weld_interfaces: replaced missing Python/NumPy include dirs of ${_n} imported rosidl_generator_py targets with ${_good}")
  endif()
endfunction()
