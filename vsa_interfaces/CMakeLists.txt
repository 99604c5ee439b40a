cmake_minimum_required(VERSION 3.16)
project(vsa_interfaces)

# Building through pip (scikit-build-core) into a venv of ROS wheels: the ROS CMake configs and
# the ament index live in the venv prefix (ros2-from-pip.md, trap 2). On apt ROS this is unset.
if(VSA_PIP_PREFIX)
  list(APPEND CMAKE_PREFIX_PATH "${VSA_PIP_PREFIX}")
  if(NOT DEFINED ENV{AMENT_PREFIX_PATH})
    set(ENV{AMENT_PREFIX_PATH} "${VSA_PIP_PREFIX}")
  endif()
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

# The PyPI wheels export include directories of the machine they were built on
# (/opt/python/...); drop those that do not exist here (ros2-from-pip.md, trap 1). On apt ROS every
# directory exists, so this changes nothing.
function(vsa_drop_missing_include_dirs)
  get_property(targets DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(dirs)
      set(kept "")
      foreach(dir IN LISTS dirs)
        if(dir MATCHES "^\\$<" OR EXISTS "${dir}")
          list(APPEND kept "${dir}")
        endif()
      endforeach()
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${kept}")
    endif()
  endforeach()
endfunction()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/JointReferences.msg"
  "msg/CartesianStiffness.msg"
  "msg/VsaJointState.msg"
  "srv/ShapeStiffness.srv"
  "srv/GetInfo.srv"
  DEPENDENCIES std_msgs builtin_interfaces
)
vsa_drop_missing_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
