<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="-1"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="60"/>
    <string name="fov_axis" value="diagonal"/>
    <transform name="to_world"><rotate y="1" angle="200"/><rotate x="1" angle="-15"/><translate x="0.4" y="0.8" z="3.5"/></transform>
    <film type="hdrfilm"><integer name="width" value="120"/><integer name="height" value="160"/><rfilter type="box"/></film>
  </sensor>
  <shape type="rectangle">
    <transform name="to_world"><scale value="4"/><rotate x="1" angle="-90"/><translate y="-1"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.6"/></bsdf>
  </shape>
  <shape type="rectangle">
    <transform name="to_world"><scale x="4" y="3"/><translate z="-2" y="1"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.55, 0.6"/></bsdf>
  </shape>
  <shape type="cube">
    <transform name="to_world"><scale value="0.25"/><rotate x="1" y="0.5" z="0.2" angle="30"/><translate x="0.5" y="0.9" z="-0.5"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.5"/></bsdf>
    <emitter type="area"><rgb name="radiance" value="6, 5, 4"/></emitter>
  </shape>
  <shape type="rectangle">
    <transform name="to_world"><scale x="0.6" y="0.8"/><rotate y="1" angle="150"/><translate x="-1" y="-0.2" z="-0.3"/></transform>
    <bsdf type="twosided"><bsdf type="conductor"><string name="material" value="none"/><rgb name="specular_reflectance" value="0.9, 0.9, 0.8"/></bsdf></bsdf>
  </shape>
  <shape type="rectangle">
    <transform name="to_world"><scale value="0.5"/><rotate x="1" angle="90"/><translate x="1.2" y="-0.3" z="-1"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.8, 0.2"/></bsdf>
  </shape>
</scene>
