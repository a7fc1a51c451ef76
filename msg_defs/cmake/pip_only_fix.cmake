# Used only by the pip-only build (scripts/build_msgs.sh), never on a real ROS install.
# The ROS 2 wheels' exported *__rosidl_generator_py targets list the include directory of the
# machine that built them (/opt/python/...), which does not exist here; CMake's generate step
# fails on it. At the end of configure, drop such non-existent /opt/python entries.
function(_comm_planner_drop_missing_includes)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(_t IN LISTS _targets)
    get_target_property(_inc ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(_inc)
      set(_kept "")
      foreach(_d IN LISTS _inc)
        if(_d MATCHES "^/opt/python/" AND NOT EXISTS "${_d}")
          continue()
        endif()
        list(APPEND _kept "${_d}")
      endforeach()
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endforeach()
endfunction()
cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _comm_planner_drop_missing_includes)
