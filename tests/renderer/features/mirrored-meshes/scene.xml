<scene version="3.0.0">
  <integrator type="path"><integer name="max_depth" value="3"/><integer name="rr_depth" value="2"/></integrator>
  <sensor type="perspective">
    <float name="fov" value="45"/>
    <string name="fov_axis" value="smaller"/>
    <transform name="to_world"><lookat origin="0, 0.2, 3.6" target="0, -0.1, 0" up="0, 1, 0"/></transform>
    <film type="hdrfilm"><integer name="width" value="150"/><integer name="height" value="100"/><rfilter type="box"/></film>
  </sensor>
  <bsdf type="diffuse" id="w"><rgb name="reflectance" value="0.6"/></bsdf>
  <shape type="rectangle"><transform name="to_world"><scale x="2" y="2"/><rotate x="1" angle="-90"/><translate y="-1"/></transform><ref id="w"/></shape>
  <shape type="rectangle"><transform name="to_world"><scale x="2" y="2"/><rotate x="1" angle="90"/><translate y="1"/></transform><ref id="w"/></shape>
  <shape type="rectangle"><transform name="to_world"><scale x="2" y="1"/><translate z="-2"/></transform><ref id="w"/></shape>
  <shape type="rectangle"><transform name="to_world"><scale x="2" y="1"/><rotate y="1" angle="90"/><translate x="-2"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.7, 0.2, 0.2"/></bsdf></shape>
  <shape type="rectangle"><transform name="to_world"><scale x="-2" y="1"/><rotate y="1" angle="90"/><translate x="2"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.7, 0.2"/></bsdf></shape>
  <shape type="obj">
    <string name="filename" value="../meshes/sphere_novn.obj"/>
    <transform name="to_world"><scale value="0.2"/><translate x="0.6" y="0.6" z="-0.8"/></transform>
    <bsdf type="diffuse"/>
    <emitter type="area"><rgb name="radiance" value="20, 18, 15"/></emitter>
  </shape>
  <shape type="cube">
    <transform name="to_world"><scale x="-0.35" y="0.5" z="0.35"/><rotate y="1" angle="25"/><translate x="-0.8" y="-0.5" z="-0.9"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.5, 0.5, 0.8"/></bsdf>
  </shape>
  <shape type="ply">
    <string name="filename" value="../meshes/sphere_le.ply"/>
    <transform name="to_world"><scale x="-0.45" y="0.45" z="0.45"/><translate x="0.4" y="-0.55" z="-0.2"/></transform>
    <bsdf type="roughconductor"><string name="material" value="none"/><string name="distribution" value="ggx"/><float name="alpha" value="0.2"/></bsdf>
  </shape>
  <shape type="obj">
    <string name="filename" value="../meshes/sphere_novn.obj"/>
    <transform name="to_world"><scale x="0.3" y="-0.3" z="0.3"/><translate x="-0.3" y="-0.7" z="0.6"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.8, 0.7, 0.2"/></bsdf>
  </shape>
</scene>
