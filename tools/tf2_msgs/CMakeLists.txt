cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter Development)

# The rosidl wheels export <dep>::<dep>__rosidl_generator_py targets whose include
# directories name the Python headers of the machine that built the wheels
# (/opt/python/...), which CMake refuses when they do not exist. Point them at this
# interpreter's headers instead.
foreach(dep builtin_interfaces std_msgs geometry_msgs)
  find_package(${dep} QUIET)
  set(target "${dep}::${dep}__rosidl_generator_py")
  if(TARGET ${target})
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(dirs)
      set(kept "")
      foreach(dir IN LISTS dirs)
        if(NOT dir MATCHES "^/opt/python/" OR EXISTS "${dir}")
          list(APPEND kept "${dir}")
        endif()
      endforeach()
      list(APPEND kept ${Python3_INCLUDE_DIRS})
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${kept}")
    endif()
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
