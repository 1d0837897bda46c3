# Included by the interface packages evslip generates, after rosidl_generate_interfaces().
#
# The ROS 2 wheels on PyPI were built on a manylinux image: their exported CMake targets name
# that machine's Python and numpy include folders (/opt/python/cp311-cp311/include/python3.11,
# .../site-packages/numpy/_core/include), which do not exist here, and CMake refuses to generate
# a build that links them. Each such missing folder of an imported target is replaced by the
# folder of the Python and numpy cmake found for this build (the same versions).
get_property(_evslip_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_evslip_t IN LISTS _evslip_targets)
  get_target_property(_evslip_inc ${_evslip_t} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _evslip_inc)
    continue()
  endif()
  set(_evslip_new "")
  foreach(_evslip_d IN LISTS _evslip_inc)
    if(NOT EXISTS "${_evslip_d}" AND _evslip_d MATCHES "/include/python3\\.[0-9]+$")
      set(_evslip_d "${Python3_INCLUDE_DIRS}")
    elseif(NOT EXISTS "${_evslip_d}" AND _evslip_d MATCHES "/numpy/(_core|core)/include$")
      set(_evslip_d "${Python3_NumPy_INCLUDE_DIRS}")
    endif()
    list(APPEND _evslip_new "${_evslip_d}")
  endforeach()
  set_target_properties(${_evslip_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_evslip_new}")
endforeach()
